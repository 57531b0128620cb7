//! The output edge: MCAP sidecars ([`sidecar`]), the Rerun recording (`rrd`, feature
//! `rerun`), PNG plots ([`plot`]). Progress display is shared, in [`crate::progress`].

pub mod commit;
pub mod json;
pub mod layout;
pub mod part;
pub mod plot;
pub mod recording;
pub mod rows;
#[cfg(feature = "rerun")]
pub mod rrd;
pub mod sidecar;
pub mod spill;
pub mod staging;
pub mod thumbnail;

/// Default largest width or height of a matrix or image in the Rerun recording
/// (`RunConfig::rrd_max_side`); larger ones are block-averaged down.
pub const DEFAULT_RRD_MAX_SIDE: usize = 2048;
