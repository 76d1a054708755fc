//! The random streams of an episode: one uniform draw shared by every generator, and the mixer
//! that derives independent-looking seeds for the streams of one episode seed (scenario, sensor
//! noise, randomisation, V2V losses, each follower of a platoon). Below every user, so that the
//! draws are the same wherever they are made.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// A uniform draw in [0, 1) from 53 random bits, identical on every platform.
#[inline]
pub fn unit(rng: &mut ChaCha8Rng) -> f64 {
    unit_of(rng.next_u64())
}

/// The uniform draw in [0, 1) of 64 random bits (their top 53).
fn unit_of(bits: u64) -> f64 {
    (bits >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// SplitMix64's finalizer: independent-looking seeds for the streams of one episode seed.
pub fn mix(seed: u64) -> u64 {
    let mut z = seed;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of stream `salt` of episode seed `seed` (each stream has a constant salt of its own).
#[inline]
pub fn stream(seed: u64, salt: u64) -> u64 {
    mix(seed ^ salt)
}

/// Two independent standard normal draws (Box-Muller) that are a function of `key` alone: for
/// streams that keep no state.
pub fn normal_pair(key: u64) -> (f64, f64) {
    let (u, v) = (1.0 - unit_of(mix(key)), unit_of(mix(key ^ 0xD1B5_4A32_D192_ED03)));
    let (s, c) = (std::f64::consts::TAU * v).sin_cos();
    let r = (-2.0 * u.ln()).sqrt();
    (r * c, r * s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn unit_draws_lie_in_the_half_open_interval() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..10_000 {
            let u = unit(&mut rng);
            assert!((0.0..1.0).contains(&u));
        }
        assert_ne!(mix(1), mix(2));
        assert_eq!(stream(7, 3), mix(7 ^ 3));
    }
}
