//! Talking to an FDM printer over a serial line: the Marlin host protocol as a pure
//! state machine ([`protocol`]), G-code framing and reply parsing ([`gcode`]), and the
//! serial transport that drives it ([`transport`]).
//!
//! Knows nothing of meshes.

pub mod gcode;
pub mod protocol;
pub mod transport;

pub use protocol::{Abort, Event, FirmwareInfo, Host, HostConfig, JobError, State};
