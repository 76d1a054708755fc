//! Road surfaces: the presets of peak friction and Magic Formula shape that a road offers the
//! friction tires ([`crate::model::tire`]), as commonly quoted (MathWorks' "Tire-Road Interaction
//! (Magic Formula)"): dry 1.0 (C 1.9, E 0.97), wet 0.82 (2.3, 1.0), snow 0.3 (2.0, 1.0), ice 0.1
//! (2.0, 1.0).

use serde::{Deserialize, Serialize};

use crate::model::tire::Adhesion;

/// Road surface presets: peak friction and Magic Formula shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Surface {
    /// Dry asphalt.
    #[default]
    Dry,
    /// Wet asphalt.
    Wet,
    /// Packed snow.
    Snow,
    /// Ice.
    Ice,
}

impl Surface {
    /// Every surface, in the order of their codes.
    pub const ALL: [Surface; 4] = [Self::Dry, Self::Wet, Self::Snow, Self::Ice];
    /// Every name, as accepted in configurations.
    pub const NAMES: [&'static str; 4] = ["dry", "wet", "snow", "ice"];

    /// The surface's peak friction and shape.
    pub fn adhesion(self) -> Adhesion {
        match self {
            Self::Dry => Adhesion::DRY,
            Self::Wet => Adhesion { mu: 0.82, shape_c: 2.3, shape_e: 1.0 },
            Self::Snow => Adhesion { mu: 0.3, shape_c: 2.0, shape_e: 1.0 },
            Self::Ice => Adhesion { mu: 0.1, shape_c: 2.0, shape_e: 1.0 },
        }
    }

    /// Peak friction coefficient `mu` (the Magic Formula's `D` per unit load).
    pub fn peak_mu(self) -> f64 {
        self.adhesion().mu
    }

    /// Index in [`Surface::ALL`].
    pub fn code(self) -> usize {
        Self::ALL.iter().position(|&s| s == self).unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_the_documented_ones() {
        let mus: Vec<f64> = Surface::ALL.iter().map(|s| s.peak_mu()).collect();
        assert_eq!(mus, [1.0, 0.82, 0.3, 0.1]);
        assert_eq!(Surface::default().adhesion(), Adhesion::default());
        assert_eq!(Surface::Ice.code(), 3);
        assert_eq!(Surface::Wet.adhesion().with_mu(Some(0.5)).mu, 0.5);
    }
}
