//! What a follower knows about the car in front: its sensors (the measured set of the paper's
//! Table 1, with noise, sample rates, delays and dropout: [`sensors`]), the sliding-mode observers
//! that estimate what is not measured (sec. III, [`observer`]), and in a CACC platoon the V2V link
//! that brings the predecessor's acceleration ([`v2v`]); with several cars ahead, which one they
//! track ([`target`]); and a lane camera for the safety filter's lane barrier ([`lane`]).

pub mod lane;
pub mod observer;
pub mod sensors;
pub mod target;
pub mod v2v;

pub use observer::{Estimates, Observers};
pub use sensors::{Measurement, Sensors};
