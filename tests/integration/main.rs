//! semseq's integration tests, in one test binary (one link of Rerun, tract and ONNX Runtime
//! instead of one per file): one module per area, helpers shared in `common`. `cargo test`
//! runs them all; `cargo test --test integration MODULE::` runs one area.

mod common;

mod attribute_models;
mod auto_states;
mod bad_inputs;
mod bags;
mod cli;
mod descriptors;
mod doc_links;
mod eval_sweep;
mod fast_vs_naive;
mod foxglove;
mod golden;
mod hmm_reference;
mod hostile_inputs;
mod hostile_names;
mod image_decoding;
mod import_info;
mod independent_writers;
mod input_formats;
mod mcap_conformance;
mod mutation_fuzz;
mod offset_search;
mod openseqslam_fidelity;
mod openseqslam_stationary;
mod output_safety;
mod position_truth;
mod ray_shards;
mod recall_at_k;
mod rrd_smoke;
mod rrd_view;
mod segments_file;
mod semantic_vs_vanilla;
mod shards;
mod source_crop;
mod streaming;
mod valid_inputs;
mod video;
mod video_av1;
mod video_import;
mod video_models;
