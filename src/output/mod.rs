//! The output edge: MCAP sidecars ([`sidecar`]), the Rerun recording (`rrd`, feature
//! `rerun`) and progress display.

pub mod progress;
pub mod recording;
#[cfg(feature = "rerun")]
pub mod rrd;
pub mod schemas;
pub mod sidecar;
