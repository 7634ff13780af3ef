//! The rig of the final experiment (report §5.2): the rail and its trapezoidal belt
//! profile ([`rail`]), and simulated Dynamixel-like servos ([`servo`]) for the pan, tilt
//! and belt joints. Pure models: time steps are passed in, nothing reads a clock. The
//! `Rig` trait's backends build on these: the simulated rig ([`sim`]) and the Dynamixel
//! rig ([`hardware`], over the host bus [`dynamixel`]; the only clock reading is its
//! `RealClock`).

pub mod check;
pub mod dynamixel;
pub mod emulator;
pub mod hardware;
pub mod protocol;
pub mod rail;
pub mod servo;
pub mod sim;
