//! The output edge: MCAP sidecars ([`sidecar`]), the Rerun recording (`rrd`, feature
//! `rerun`), PNG plots ([`plot`]). Progress display is shared, in [`crate::progress`].

pub mod commit;
pub mod json;
pub mod plot;
pub mod recording;
#[cfg(feature = "rerun")]
pub mod rrd;
pub mod sidecar;
pub mod staging;
