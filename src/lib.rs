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
//! 3. [`difference`]: the difference matrix D.
//! 4. [`segment`]: Gaussian-HMM segmentation of the reference attributes.
//! 5. [`enhance`]: contrast enhancement over a fixed window (vanilla) or the segment (semantic).
//! 6. [`search`]: the sequence search and uniqueness ratio.
//! 7. [`evaluate`]: precision, recall and F1 against ground truth.
//! 8. [`output`]: MCAP sidecars and the Rerun recording (the other edge).
//!
//! [`pipeline`] runs stages 2-7 on plain data; [`run`] ties the edges to it; [`report`] is
//! `semseq eval` (precision-recall of a finished run), [`sweep`] `semseq sweep` (Fig. 6) and
//! [`diff`] `semseq diff` (regression comparison of two outputs).
//! Two helpers sit beside the run: [`import`] packs an image folder into a traversal recording
//! and [`info`] describes a recording.

pub mod attributes;
pub mod diff;
pub mod difference;
pub mod display;
pub mod enhance;
pub mod error;
pub mod evaluate;
pub mod import;
pub mod info;
pub mod input;
pub mod model;
pub mod output;
pub mod params;
pub mod pipeline;
pub mod preprocess;
pub mod report;
pub mod rng;
pub mod run;
pub mod search;
pub mod segment;
pub mod setting;
pub mod sweep;
pub mod timing;
pub mod types;

pub use error::{Error, ErrorKind, Result};
