//! `semseq attributes`: run a scene-attribute model ([`crate::model`]) on every frame of a
//! recording and write the vectors as a `semseq.SceneAttributes` recording, which
//! `--attributes ATTRS.mcap` then reads ([`crate::attributes::FileSource`]).

use std::path::PathBuf;

use crate::attributes::{bad_model_output, model_outputs};
use crate::error::Result;
use crate::input::image;
use crate::input::{RawMessage, ReadOptions};
use crate::model::{Backend, ImageModel, Transform};
use crate::output::commit::{Input, Target};
use crate::setting::Setting;

/// What `semseq attributes` is asked to do.
#[derive(Debug, Clone)]
pub struct AttributesConfig {
    /// The recording whose frames are labelled.
    pub recording: PathBuf,
    /// The ONNX model (its manifest beside it, `MODEL.json`).
    pub model: PathBuf,
    /// The attribute recording to write.
    pub out: PathBuf,
    /// `--image-topic` (default: the only image channel).
    pub image_topic: Option<String>,
    /// Topic of the attribute channel written.
    pub topic: String,
    /// Overrides the manifest's transform.
    pub transform: Option<Transform>,
    /// The inference engine.
    pub backend: Backend,
    /// Keep every N-th frame.
    pub every: usize,
    /// Replace `out` if it exists.
    pub force: bool,
    /// `--max-frame-pixels`: the largest frame decoded.
    pub max_frame_pixels: u64,
}

/// What `semseq attributes` did.
#[derive(Debug, Clone)]
pub struct AttributesReport {
    /// Frames labelled.
    pub frames: usize,
    /// D, the length of each vector.
    pub dims: usize,
    /// The image topic read.
    pub image_topic: String,
    /// The model's input size (height, width).
    pub input_size: (usize, usize),
    /// How the raw outputs became [0, 1].
    pub transform: Transform,
    /// Wall time of the whole command.
    pub seconds: f64,
}

/// `semseq attributes`: run the model on every frame (after `every`) of the recording and write
/// a recording with one `semseq.SceneAttributes` message per frame at its log time (header time
/// kept), with the model, its sha256, the labels and the preprocessing as channel metadata.
pub fn compute_recording(cfg: &AttributesConfig) -> Result<AttributesReport> {
    // The output is checked before the model runs: a new file, or with --force one semseq
    // wrote; never the recording or the model read.
    let inputs = vec![
        Input::new(Setting::Recording, &cfg.recording),
        Input::new(Setting::Model, &cfg.model),
        Input::manifest(Setting::Model, &cfg.model.with_extension("json")),
    ];
    let target = Target::prepare_file(&cfg.out, Setting::OutFile, "attributes", cfg.force, inputs)?;
    let clock = std::time::Instant::now();
    let model = ImageModel::load_with(&cfg.model, cfg.transform, &cfg.backend)?;
    let opts = ReadOptions { image_topic: cfg.image_topic.clone(), ..ReadOptions::default() };
    let images = crate::input::read_image_messages(&crate::input::InputSpec::file(&cfg.recording), &opts)?;
    let wanted: Vec<usize> = (0..images.messages.len()).step_by(cfg.every.max(1)).collect();
    let outputs = model_outputs(&model, &cfg.recording, &images, &wanted, cfg.max_frame_pixels, "attributes")?;
    let frames: Vec<&RawMessage> = outputs.iter().map(|o| &images.messages[o.0]).collect();
    no_picture_note(&cfg.recording, &images.topic, wanted.len(), frames.len());
    let raw = outputs.into_iter().map(|o| o.1).collect();
    let values = crate::model::finish_outputs(raw, model.transform, model.dims).map_err(bad_model_output(
        &model,
        &cfg.recording,
        &frames,
    ))?;
    let metadata = model.metadata(&cfg.recording, &images.topic, true);
    let labels = model.labels.clone().unwrap_or_default();
    let rows: Vec<(u64, u64, &[f64])> = image::frame_stamps(images.schema, &frames)
        .into_iter()
        .zip(&values)
        .map(|((log_time, stamp), v)| (log_time, stamp, v.as_slice()))
        .collect();
    crate::output::recording::write_attribute_file(target.staging(), &cfg.topic, &labels, &metadata, &rows)?;
    target.commit(&[])?;
    Ok(AttributesReport {
        frames: frames.len(),
        dims: values.first().map_or(0, |v| v.len()),
        image_topic: images.topic,
        input_size: model.input_size,
        transform: model.transform,
        seconds: clock.elapsed().as_secs_f64(),
    })
}

/// The warning when some of the `wanted` frames of a video stream gave no picture (before its
/// first keyframe, or parameter sets alone): they have no vector, and `semseq run` skips them too.
pub fn no_picture_note(path: &std::path::Path, topic: &str, wanted: usize, got: usize) {
    if got < wanted {
        log::warn!(
            "{}: {} of the {wanted} frames on {topic} have no vector: before the video's first keyframe (or \
             parameter sets alone), they cannot be decoded (semseq run skips them too)",
            crate::display::display_path(path),
            wanted - got
        );
    }
}
