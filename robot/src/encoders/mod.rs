//! Wheel encoders: the AX-12W's absolute position with its 60° blind zone, and a wrapping
//! quadrature counter, each turned into an accumulated wheel angle. Sans-IO.

pub mod ax12;
pub mod quadrature;

pub use ax12::{Ax12Config, Ax12Unwrapper, ReadingOutcome, WheelAngle};
pub use quadrature::{QuadratureCounter, QuadratureError};
