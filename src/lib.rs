//! semseq: semantic SeqSLAM over MCAP traversals.
//!
//! An implementation of Garg, Jacobson, Kumar and Milford, "Improving Condition- and
//! Environment-Invariant Place Recognition with Semantic Place Categorization" (IROS 2017), on
//! top of a faithful port of OpenSeqSLAM (Sünderhauf 2013). The modules follow the pipeline:
//!
//! 1. [`input`]: MCAP recordings -> frames, timestamps and scene-attribute vectors (the edge);
//!    [`model`] computes the vectors from the images with an ONNX network, [`attributes`] says
//!    where they come from.
//! 2. [`preprocess`]: grey, resize, crop, patch normalisation.
//! 3. [`difference`]: the difference matrix D (SeqSLAM's sums of absolute differences), or
//!    [`descriptor`]: D from learned per-frame descriptors (`1 - cos` or L2 distance), which
//!    [`descriptor_source`] reads or computes.
//! 4. [`segment`]: Gaussian-HMM segmentation of the reference attributes.
//! 5. [`enhance`]: contrast enhancement over a fixed window (vanilla) or the segment (semantic).
//! 6. [`search`]: the sequence search and uniqueness ratio.
//! 7. [`evaluate`]: precision, recall and F1 against ground truth.
//! 8. [`output`]: MCAP sidecars and the Rerun recording (the other edge).
//!
//! [`pipeline`] runs stages 2-7 on plain data. The commands stand side by side in [`command`]:
//! [`command::run`] ties the edges to the pipeline, [`command::eval`] is `semseq eval`
//! (precision-recall of a finished run), [`command::sweep`] `semseq sweep` (Fig. 6),
//! [`command::diff`] `semseq diff` (regression comparison of two outputs), [`command::import`]
//! packs an image folder into a traversal recording, [`command::info`] describes a recording and
//! [`command::attributes`] runs a scene-attribute model over one.
//! [`format`](mod@format) holds the names, message structs and schemas both edges share.
//!
//! # Front door
//!
//! What a library user needs is re-exported at the crate root: the parameters ([`Params`],
//! [`Preset`]), the request of a whole run with its outputs ([`RunConfig`], [`execute`],
//! [`RunReport`]), reading a recording ([`read_traversal`], [`ReadOptions`], [`Traversal`]),
//! the numeric pipeline on plain data ([`run_pipeline`], [`AttributeMatrix`], [`PipelineResult`],
//! [`MethodResult`], [`Match`], [`Method`]) and the errors ([`Error`], [`ErrorKind`],
//! [`Setting`]). Errors name the library's settings by their fields (`search.ds`), never by
//! command-line flags; the `semseq` binary words them as its flags.
//!
//! Matching the committed fixture recordings, with the scene attributes of the reference for
//! the semantic method:
//!
//! ```
//! use std::path::Path;
//! use semseq::{read_traversal, run_pipeline, AttributeMatrix, Method, Params, Preset, ReadOptions};
//!
//! let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
//! let params = Params::preset(Preset::Paper);
//! let with_attributes = ReadOptions { every: 1, need_attributes: true, ..ReadOptions::default() };
//! let reference = read_traversal(&fixtures.join("reference.mcap"), &with_attributes, &params.preprocess)?;
//! let query = read_traversal(&fixtures.join("query.mcap"), &ReadOptions { every: 1, ..ReadOptions::default() }, &params.preprocess)?;
//! let attributes = reference.attributes.as_ref().map(|a| AttributeMatrix { values: &a.values, dims: a.dims });
//! let result = run_pipeline(&reference.normalised, &query.normalised, attributes, &[Method::Vanilla, Method::Semantic], &params)?;
//! for m in &result.methods {
//!     let accepted = m.matches.iter().filter(|x| x.accepted).count();
//!     assert!(accepted > 0, "{}: no match accepted", m.method.name());
//! }
//! # Ok::<(), semseq::Error>(())
//! ```

#![warn(missing_docs)]
// No function over 80 lines (clippy.toml): a conductor reads as a table of contents.
#![warn(clippy::too_many_lines)]

pub mod attributes;
pub mod command;
pub mod descriptor;
pub mod descriptor_source;
pub mod difference;
pub mod display;
pub mod enhance;
pub mod error;
pub mod evaluate;
pub mod files;
pub mod format;
pub mod input;
pub mod model;
pub mod output;
pub mod params;
pub mod pipeline;
pub mod position;
pub mod preprocess;
pub mod progress;
pub mod rng;
pub mod search;
pub mod segment;
pub mod setting;
pub mod timing;
pub mod types;

pub use command::run::{execute, RunConfig, RunReport};
pub use error::{Error, ErrorKind, Result};
pub use input::{read_traversal, ReadOptions, Traversal};
pub use params::{Params, Preset};
pub use pipeline::{run_pipeline, AttributeMatrix, MethodResult, PipelineResult};
pub use setting::{Message, Setting};
pub use types::{Match, Method};
