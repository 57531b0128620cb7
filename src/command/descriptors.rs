//! `semseq descriptors`: run a descriptor model ([`crate::model`]) on every frame of a recording
//! and write the vectors, as a `semseq.Descriptor` recording (`DESC.mcap`) or an N x D float32
//! `.npy` array in frame order (`DESC.npy`), which `--descriptor` then reads
//! ([`crate::descriptor_source::DescriptorSource`]) and other tools load.

use std::path::PathBuf;

use crate::descriptor_source::describe_frames;
use crate::error::{Error, Result};
use crate::input::image;
use crate::input::{RawMessage, ReadOptions};
use crate::model::{Backend, ImageModel};
use crate::output::commit::{Input, Target};
use crate::setting::Setting;

/// What `semseq descriptors` is asked to do.
#[derive(Debug, Clone)]
pub struct DescriptorsConfig {
    /// The recording whose frames are described.
    pub recording: PathBuf,
    /// The ONNX model (its manifest beside it, `MODEL.json`).
    pub model: PathBuf,
    /// The file to write: `.mcap` or `.npy`.
    pub out: PathBuf,
    /// `--image-topic` (default: the only image channel).
    pub image_topic: Option<String>,
    /// Topic of the descriptor channel written (`.mcap`).
    pub topic: String,
    /// The inference engine.
    pub backend: Backend,
    /// Replace `out` if it exists.
    pub force: bool,
    /// `--max-frame-pixels`: the largest frame decoded.
    pub max_frame_pixels: u64,
}

/// The kind of file `semseq descriptors` writes, from its extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DescriptorFormat {
    /// A recording with one `semseq.Descriptor` message per frame.
    Mcap,
    /// An N x D float32 `.npy` array, one row per frame in log-time order.
    Npy,
}

impl DescriptorFormat {
    /// The format `path` names by its extension (`.mcap` or `.npy`, any case).
    pub fn of(path: &std::path::Path) -> Result<Self> {
        match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("mcap") => Ok(DescriptorFormat::Mcap),
            Some("npy") => Ok(DescriptorFormat::Npy),
            _ => Err(Error::InvalidSetting(crate::msg![
                Setting::OutFile,
                format!(
                    " {}: name a .mcap (a semseq.Descriptor channel) or a .npy (an N x D float32 array)",
                    crate::display::display_path(path)
                )
            ])),
        }
    }
}

/// What `semseq descriptors` did.
#[derive(Debug, Clone)]
pub struct DescriptorsReport {
    /// Frames described (every message of the image channel).
    pub frames: usize,
    /// D, the length of each vector.
    pub dims: usize,
    /// The image topic read.
    pub image_topic: String,
    /// The model's input size (height, width).
    pub input_size: (usize, usize),
    /// What was written.
    pub format: DescriptorFormat,
    /// Wall time of decoding, preprocessing and inference.
    pub inference_seconds: f64,
    /// Wall time of the whole command.
    pub seconds: f64,
}

/// `semseq descriptors`: the model's output vector for every frame of the image channel (in
/// log-time order), written as `cfg.out` says; nothing is written when a frame fails.
pub fn compute_descriptors(cfg: &DescriptorsConfig) -> Result<DescriptorsReport> {
    let format = DescriptorFormat::of(&cfg.out)?;
    let inputs = vec![
        Input::new(Setting::Recording, &cfg.recording),
        Input::new(Setting::Model, &cfg.model),
        Input::manifest(Setting::Model, &cfg.model.with_extension("json")),
    ];
    let target = match format {
        DescriptorFormat::Npy => {
            Target::prepare_npy_file(&cfg.out, Setting::OutFile, "descriptors", cfg.force, inputs)?
        }
        DescriptorFormat::Mcap => Target::prepare_file(&cfg.out, Setting::OutFile, "descriptors", cfg.force, inputs)?,
    };
    let clock = std::time::Instant::now();
    let model = ImageModel::load_with(&cfg.model, None, &cfg.backend)?;
    let opts = ReadOptions { image_topic: cfg.image_topic.clone(), ..ReadOptions::default() };
    let images = crate::input::read_image_messages(&crate::input::InputSpec::file(&cfg.recording), &opts)?;
    let wanted: Vec<usize> = (0..images.messages.len()).collect();
    if format == DescriptorFormat::Npy && images.schema.is_video() {
        // Checked again after the model; here before it runs: a stream that does not start
        // with a keyframe leaves the first rows without a picture.
        let first = images.schema.access_unit(&images.messages[0].data).and_then(|u| u.ok());
        let codec = |u: &crate::input::video::AccessUnit<'_>| crate::input::video::Codec::parse(&u.format);
        if !first.is_some_and(|u| codec(&u).is_some_and(|c| crate::input::video::is_keyframe(c, &u.data))) {
            return Err(Error::Descriptors {
                path: cfg.out.clone(),
                reason: format!(
                    "the video on {} does not start with a keyframe: its first messages give no picture, and an \
                     .npy has one row per message: write a .mcap instead (its vectors are paired with the frames \
                     by log time)",
                    images.topic
                ),
            });
        }
    }
    let inference = std::time::Instant::now();
    // Finite values of one length; zero vectors are kept (an l2 run can use them).
    let l2 = crate::descriptor::Distance::L2;
    let described = describe_frames(&model, &cfg.recording, &images, &wanted, cfg.max_frame_pixels, l2)?;
    let frames: Vec<&RawMessage> = described.iter().map(|d| &images.messages[d.0]).collect();
    if format == DescriptorFormat::Npy && frames.len() < wanted.len() {
        // An .npy row is a message of the channel (docs/descriptors.md): no gaps.
        return Err(Error::Descriptors {
            path: cfg.out.clone(),
            reason: format!(
                "{} of the {} messages on {} give no picture (a video's frames before its first keyframe), and an \
                 .npy has one row per message: write a .mcap instead (its vectors are paired with the frames by log \
                 time)",
                wanted.len() - frames.len(),
                wanted.len(),
                images.topic
            ),
        });
    }
    crate::command::attributes::no_picture_note(&cfg.recording, &images.topic, wanted.len(), frames.len());
    let raw: Vec<Vec<f32>> = described.into_iter().map(|d| d.1).collect();
    let inference_seconds = inference.elapsed().as_secs_f64();
    let dims = raw.first().map_or(0, Vec::len);
    match format {
        DescriptorFormat::Npy => {
            let bytes = crate::input::descriptors::npy_bytes(raw.len(), dims, &raw.concat());
            std::fs::write(target.staging(), bytes)
                .map_err(|source| Error::Write { path: target.staging().to_path_buf(), source })?;
        }
        DescriptorFormat::Mcap => {
            let rows: Vec<(u64, u64, &[f32])> = image::frame_stamps(images.schema, &frames)
                .into_iter()
                .zip(&raw)
                .map(|((log_time, stamp), v)| (log_time, stamp, v.as_slice()))
                .collect();
            let metadata = model.metadata(&cfg.recording, &images.topic, false);
            crate::output::recording::write_descriptor_file(target.staging(), &cfg.topic, &metadata, &rows)?;
        }
    }
    target.commit(&[])?;
    Ok(DescriptorsReport {
        frames: frames.len(),
        dims,
        image_topic: images.topic,
        input_size: model.input_size,
        format,
        inference_seconds,
        seconds: clock.elapsed().as_secs_f64(),
    })
}
