//! The output edge: MCAP sidecars ([`sidecar`]), the Rerun recording (`rrd`, feature
//! `rerun`), PNG plots ([`plot`]) and progress display.

pub mod commit;
pub mod json;
pub mod plot;
pub mod progress;
pub mod recording;
#[cfg(feature = "rerun")]
pub mod rrd;
pub mod sidecar;
pub mod staging;
