//! The frames of one traversal: the image channel chosen (the named topic, or the only one),
//! its messages read in log-time order, decoded and preprocessed in parallel, paired with the
//! scene-attribute vectors of the same frames ([`super::attributes`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rayon::prelude::*;

use super::attributes::{attribute_channel, read_attributes, Attributes};
use super::image_msg::{self, ImageSchema};
use super::recording::{describe_channel, RawMessage, Recording};
use crate::error::{Error, Result};
use crate::params::PreprocessParams;
use crate::preprocess::preprocess_owned;
use crate::types::GreyImage;

/// One traversal, ready for the numeric stages.
#[derive(Debug, Clone)]
pub struct Traversal {
    /// The file as the user named it.
    pub path: PathBuf,
    pub image_topic: String,
    /// Log time of each kept frame (ns).
    pub log_times: Vec<u64>,
    /// Header stamp of each kept frame (ns), where the message has one.
    pub header_times: Vec<Option<u64>>,
    /// Recorded frame size (width, height).
    pub source_size: (usize, usize),
    /// Grey images after resize and crop (for viewing).
    pub images: Vec<GreyImage>,
    /// Patch-normalised images (what SeqSLAM compares).
    pub normalised: Vec<Vec<u8>>,
    pub attributes: Option<Attributes>,
    /// What was unusual about the recording (also logged as warnings): no summary, messages
    /// out of order, duplicate log times, skipped frames.
    pub warnings: Vec<String>,
    /// Wall time of reading and decoding, and of preprocessing.
    pub decode_time: std::time::Duration,
    pub preprocess_time: std::time::Duration,
    /// For each kept frame, its index among the channel's frames after `--every` (the index
    /// ground truth uses); equal to the position unless bad frames were skipped.
    pub recorded_index: Vec<usize>,
    /// Frames dropped by `--skip-bad-frames`, in order.
    pub skipped: Vec<SkippedFrame>,
    /// The `--every` the frames were read with (frame k is image message
    /// `recorded_index[k] * every` of the channel, in log-time order).
    pub every: usize,
    /// The pixel budget the frames were decoded with (`--max-frame-pixels`), for stages that
    /// decode them again (an attribute model's colour frames).
    pub max_frame_pixels: u64,
}

/// A frame that could not be decoded and was dropped (`--skip-bad-frames`).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct SkippedFrame {
    /// Index among the channel's frames after `--every`.
    pub index: usize,
    pub log_time: u64,
    pub reason: String,
}

/// What to read from a recording.
#[derive(Debug, Clone)]
pub struct ReadOptions {
    /// `--image-topic` (or the per-side flag); `None`: the only image channel.
    pub image_topic: Option<String>,
    /// The setting that gives the topic, for error messages (default
    /// [`Setting::ImageTopic`](crate::setting::Setting::ImageTopic)).
    pub image_topic_setting: crate::setting::Setting,
    /// `--attribute-topic`; `None`: the channel with schema `semseq.SceneAttributes`.
    pub attribute_topic: Option<String>,
    /// Whether attributes must be present (semantic method on the reference).
    pub need_attributes: bool,
    /// How recorded attribute values become [0, 1] (`--attribute-transform`, default none).
    pub attribute_transform: crate::model::Transform,
    /// The method needing them, for error messages.
    pub method_name: String,
    /// Keep every N-th image.
    pub every: usize,
    /// Drop frames that cannot be decoded (reported) instead of failing.
    pub skip_bad_frames: bool,
    /// Decode JPEG frames at reduced DCT scale, no smaller than the resize target
    /// (`--jpeg-scaled-decode`, [`image_msg::decode_jpeg_scaled`]).
    pub jpeg_scaled_decode: bool,
    /// The largest frame decoded, in pixels (`--max-frame-pixels`; default
    /// [`image_msg::DEFAULT_MAX_FRAME_PIXELS`]): a larger one is a bad frame, refused from its
    /// header before its pixels are allocated.
    pub max_frame_pixels: u64,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            image_topic: None,
            image_topic_setting: crate::setting::Setting::ImageTopic,
            attribute_topic: None,
            need_attributes: false,
            attribute_transform: Default::default(),
            method_name: String::new(),
            every: 0,
            skip_bad_frames: false,
            jpeg_scaled_decode: false,
            max_frame_pixels: image_msg::DEFAULT_MAX_FRAME_PIXELS,
        }
    }
}

fn image_schema_of(ch: &mcap::Channel) -> Option<ImageSchema> {
    let s = ch.schema.as_ref()?;
    ImageSchema::detect(&s.name, &s.encoding, &ch.message_encoding)
}

/// Pick the image channel: the named topic, or the only one.
fn pick_image_channel(
    path: &Path,
    channels: &BTreeMap<u16, Arc<mcap::Channel<'_>>>,
    opts: &ReadOptions,
) -> Result<(u16, String, ImageSchema)> {
    let images: Vec<_> = channels.values().filter(|c| image_schema_of(c).is_some()).collect();
    let listed = |v: &[&Arc<mcap::Channel>]| v.iter().map(|c| describe_channel(c)).collect::<Vec<_>>();
    match &opts.image_topic {
        Some(topic) => {
            let Some(ch) = channels.values().find(|c| &c.topic == topic) else {
                return Err(Error::TopicNotFound {
                    path: path.to_path_buf(),
                    topic: topic.clone(),
                    setting: opts.image_topic_setting,
                    kind: "image".into(),
                    available: listed(&images),
                });
            };
            let schema = image_schema_of(ch).ok_or_else(|| Error::UnsupportedSchema {
                path: path.to_path_buf(),
                topic: topic.clone(),
                schema: ch.schema.as_ref().map_or(String::new(), |s| s.name.clone()),
                encoding: ch.message_encoding.clone(),
                kind: "images".into(),
            })?;
            Ok((ch.id, ch.topic.clone(), schema))
        }
        None => match images.as_slice() {
            [only] => Ok((only.id, only.topic.clone(), image_schema_of(only).expect("filtered"))),
            [] => Err(Error::NoImageChannel {
                path: path.to_path_buf(),
                available: channels.values().map(|c| describe_channel(c)).collect(),
            }),
            many => Err(Error::AmbiguousImageChannel {
                path: path.to_path_buf(),
                count: many.len(),
                setting: opts.image_topic_setting,
                available: listed(many),
            }),
        },
    }
}

/// Read and preprocess one traversal.
pub fn read_traversal(path: &Path, opts: &ReadOptions, pre: &PreprocessParams) -> Result<Traversal> {
    read_recording(&Recording::open(path)?, opts, pre)
}

/// [`read_traversal`] of a recording already open (or held in memory: [`Recording::from_bytes`]).
pub fn read_recording(rec: &Recording, opts: &ReadOptions, pre: &PreprocessParams) -> Result<Traversal> {
    let clock = std::time::Instant::now();
    let path = rec.path();
    let channels = rec.channels()?;
    if channels.is_empty() && rec.is_truncated() {
        return Err(Error::NothingRecovered { path: path.to_path_buf() });
    }
    let (image_id, image_topic, schema) = pick_image_channel(path, &channels, opts)?;

    // The attribute channel, if any.
    let attr_channel = attribute_channel(path, &channels, opts.attribute_topic.as_deref())?;
    if opts.need_attributes && attr_channel.is_none() {
        return Err(Error::NoAttributeChannel { path: path.to_path_buf(), method: opts.method_name.clone() });
    }
    let attr_channel = attr_channel.filter(|_| opts.need_attributes);

    let mut ids = vec![image_id];
    ids.extend(attr_channel.as_ref().map(|c| c.id));
    let (messages, notes) = rec.messages(&ids)?;
    for n in &notes {
        log::warn!("{n}");
    }
    let images: Vec<(u64, &[u8])> = messages
        .iter()
        .filter(|m| m.channel == image_id)
        .map(|m| (m.log_time, m.data.as_slice()))
        .step_by(opts.every.max(1))
        .collect();
    if images.is_empty() {
        return Err(Error::NoFrames { path: path.to_path_buf(), topic: image_topic });
    }

    let jpeg_min_size = opts.jpeg_scaled_decode.then_some((pre.width, pre.height));
    let progress =
        crate::progress::bar(images.len() as u64, &format!("decoding {}", crate::display::display_path(path)));
    // Decoded and preprocessed frame by frame: a full-resolution frame lives only until its
    // 64x32 results are made, so memory is threads x one frame, not the whole traversal.
    let results: Vec<std::result::Result<Frame, String>> = images
        .par_iter()
        .map(|&(_, data)| {
            let start = std::time::Instant::now();
            let r = image_msg::decode_with(schema, data, jpeg_min_size, opts.max_frame_pixels).map(|d| {
                let decoded = std::time::Instant::now();
                let size = (d.image.width, d.image.height);
                let (image, normalised) = preprocess_owned(d.image, pre);
                Frame {
                    header_time: d.header_time,
                    size,
                    image,
                    normalised,
                    decode: decoded - start,
                    preprocess: decoded.elapsed(),
                }
            });
            progress.inc(1);
            r
        })
        .collect();
    progress.finish_and_clear();
    let mut notes = notes;
    let mut decoded = Vec::with_capacity(images.len());
    let mut recorded_index = Vec::with_capacity(images.len());
    let mut skipped = Vec::new();
    for (index, (r, &(log_time, _))) in results.into_iter().zip(&images).enumerate() {
        match r {
            Ok(d) => {
                decoded.push(d);
                recorded_index.push(index);
            }
            Err(reason) if opts.skip_bad_frames => skipped.push(SkippedFrame { index, log_time, reason }),
            Err(reason) => {
                return Err(Error::BadFrame {
                    path: path.to_path_buf(),
                    topic: image_topic,
                    index,
                    log_time,
                    reason: format!("{reason} (--skip-bad-frames drops such frames)"),
                })
            }
        }
    }
    if !skipped.is_empty() {
        let first: Vec<String> = skipped
            .iter()
            .take(3)
            .map(|s| format!("frame {} at log time {} ns: {}", s.index, s.log_time, s.reason))
            .collect();
        let note = format!(
            "{}: skipped {} of {} frames that could not be decoded (--skip-bad-frames), e.g. {}",
            crate::display::display_path(path),
            skipped.len(),
            images.len(),
            first.join("; ")
        );
        log::warn!("{note}");
        notes.push(note);
    }
    if decoded.is_empty() {
        return Err(Error::BadFrame {
            path: path.to_path_buf(),
            topic: image_topic,
            index: 0,
            log_time: images[0].0,
            reason: format!("none of the {} frames can be decoded: {}", images.len(), skipped[0].reason),
        });
    }
    let first = decoded[0].size;
    if let Some((index, d)) = decoded.iter().enumerate().find(|(_, d)| d.size != first) {
        return Err(Error::FrameSizeMismatch { path: path.to_path_buf(), index, first, other: d.size });
    }
    // Decoding and preprocessing ran interleaved: the wall time is split between them in
    // proportion to the time the frames spent in each.
    let wall = clock.elapsed();
    let (in_decode, in_preprocess): (std::time::Duration, std::time::Duration) =
        decoded.iter().fold(Default::default(), |(a, b), f| (a + f.decode, b + f.preprocess));
    let total = (in_decode + in_preprocess).as_secs_f64();
    let decode_time = if total > 0.0 { wall.mul_f64(in_decode.as_secs_f64() / total) } else { wall };
    let preprocess_time = wall.saturating_sub(decode_time);
    let header_times: Vec<Option<u64>> = decoded.iter().map(|d| d.header_time).collect();
    let processed: Vec<(GreyImage, Vec<u8>)> = decoded.into_iter().map(|f| (f.image, f.normalised)).collect();
    let log_times: Vec<u64> = recorded_index.iter().map(|&i| images[i].0).collect();

    let (mut log_times, mut header_times, mut recorded_index, mut processed) =
        (log_times, header_times, recorded_index, processed);
    let attributes = match attr_channel {
        None => None,
        Some(ch) => {
            let paired = read_attributes(
                path,
                &ch,
                &messages,
                &log_times,
                &header_times,
                opts.attribute_transform,
                rec.is_truncated(),
            )?;
            if let Some(n) = paired.note {
                log::warn!("{n}");
                notes.push(n);
            }
            if paired.dropped > 0 {
                // The cut-off file lost the vectors of its last frames with the rest of their chunk.
                let keep = log_times.len() - paired.dropped;
                let note = format!(
                    "{}: the recording is cut off: dropped the last {} of {} frames (from log time {} ns), whose attribute vectors are in the lost part",
                    crate::display::display_path(path),
                    paired.dropped,
                    log_times.len(),
                    log_times[keep]
                );
                log::warn!("{note}");
                notes.push(note);
                log_times.truncate(keep);
                header_times.truncate(keep);
                recorded_index.truncate(keep);
                processed.truncate(keep);
            }
            Some(paired.attributes)
        }
    };
    let (images, normalised) = processed.into_iter().unzip();
    Ok(Traversal {
        path: path.to_path_buf(),
        image_topic,
        log_times,
        header_times,
        source_size: first,
        images,
        normalised,
        attributes,
        warnings: notes,
        decode_time,
        preprocess_time,
        recorded_index,
        skipped,
        every: opts.every.max(1),
        max_frame_pixels: opts.max_frame_pixels,
    })
}

/// One frame after decoding and preprocessing: what a traversal keeps of it.
struct Frame {
    header_time: Option<u64>,
    /// Recorded size (width, height).
    size: (usize, usize),
    /// After resize and crop.
    image: GreyImage,
    normalised: Vec<u8>,
    /// Time spent decoding and preprocessing it.
    decode: std::time::Duration,
    preprocess: std::time::Duration,
}

/// The image messages of one channel (chosen as [`read_traversal`] chooses it), in log-time
/// order, not decoded: every message, before `--every`.
pub struct ImageMessages {
    pub topic: String,
    pub schema: ImageSchema,
    pub messages: Vec<RawMessage>,
}

/// The image channel of `rec` that `opts` names (or the only one) and its messages.
pub fn image_messages(rec: &Recording, opts: &ReadOptions) -> Result<ImageMessages> {
    let channels = rec.channels()?;
    if channels.is_empty() && rec.is_truncated() {
        return Err(Error::NothingRecovered { path: rec.path().to_path_buf() });
    }
    let (id, topic, schema) = pick_image_channel(rec.path(), &channels, opts)?;
    let (messages, notes) = rec.messages(&[id])?;
    for n in &notes {
        log::warn!("{n}");
    }
    if messages.is_empty() {
        return Err(Error::NoFrames { path: rec.path().to_path_buf(), topic });
    }
    Ok(ImageMessages { topic, schema, messages })
}
