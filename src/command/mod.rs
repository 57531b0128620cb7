//! The commands, side by side on one floor. Each reads its inputs through [`crate::input`],
//! runs the numeric stages, and writes through [`crate::output`]; no command calls another.
//!
//! - [`run`]: `semseq run`, both traversals through the pipeline, the outputs written.
//! - [`sweep`]: `semseq sweep`, the run over a grid of parameters (the paper's Fig. 6).
//! - [`eval`]: `semseq eval`, precision-recall of a finished run against ground truth.
//! - [`diff`]: `semseq diff`, regression comparison of two finished runs.
//! - [`info`]: `semseq info`, what a recording holds.
//! - [`import`]: `semseq import`, an image folder packed into a traversal recording.
//! - [`attributes`]: `semseq attributes`, a scene-attribute model run over a recording.
//! - [`descriptors`]: `semseq descriptors`, a descriptor model run over a recording.
//! - [`layout`]: `semseq layout`, the Foxglove layout of a run's sidecars.
//! - [`merge`]: `semseq merge`, the parts of a sharded run (`run --query-shard`) assembled.
//!
//! [`request`] is what `run` and `sweep` share: the request ([`RunConfig`](request::RunConfig)),
//! reading both traversals and segmenting the reference.

pub mod attributes;
pub mod descriptors;
pub mod diff;
pub mod eval;
pub mod import;
pub mod info;
pub mod layout;
pub mod merge;
pub mod request;
pub mod run;
pub mod sweep;
