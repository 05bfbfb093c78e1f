//! The `primas` program's parts, one module per job; `main.rs` is only the command line.
//!
//! * [`vbox`]: the virtual PRIMAS box (`simulate`): scenes → rendered lines → firmware → bytes.
//! * [`detect`]: camera footage (images, video, live streams) → the box's detection → the
//!   same MCAP log (`detect`).
//! * [`record`]: bytes → decoded packets → frames → an MCAP log (`record`), from a serial
//!   port, TCP or UDP ([`net`] is the virtual box's network end).
//! * [`log`]: the MCAP topics and schemas, the one writer and the one reader.
//! * [`calibrate`]: identification and calibration from a recording (`calibrate`).
//! * [`tracks`]: reconstruction (`reconstruct`), exports (`export`), `info`.
//! * [`live`], [`qtm`]: `record --live`: reconstruction as frames arrive, served over the
//!   Qualisys real-time protocol.
//! * [`c3d`]: the C3D writer; [`openptv`]: tracks as OpenPTV's results (`export --format openptv`).
//! * [`demo`]: the whole chain on the simulated rig (`demo`).

pub mod c3d;
pub mod calibrate;
pub mod demo;
pub mod detect;
#[cfg(feature = "foxglove-ws")]
pub mod foxglove_live;
pub mod frame_matchers;
pub mod hostile;
pub mod import;
pub mod labels;
pub mod live;
pub mod log;
pub mod mcap_check;
pub mod net;
pub mod openptv;
pub mod qtm;
pub mod record;
pub mod report;
pub mod tracks;
pub mod vbox;
