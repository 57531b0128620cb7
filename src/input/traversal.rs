//! The frames of one traversal: the image channel chosen (the named topic, or the only one),
//! its messages read in log-time order, decoded and preprocessed in parallel, paired with the
//! scene-attribute vectors of the same frames ([`super::attributes`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rayon::prelude::*;

use super::attributes::{attribute_channel, read_attributes, Attributes};
use super::image::{self, ImageSchema};
use super::recording::{describe_channel, RawMessage, Recording};
use crate::error::{Error, Result};
use crate::input::container::{open_input, InputSpec};
use crate::params::PreprocessParams;
use crate::preprocess::preprocess_owned;
use crate::types::GreyImage;

/// One traversal, ready for the numeric stages.
#[derive(Debug, Clone)]
pub struct Traversal {
    /// The file as the user named it (for several files, their names joined by ` + `).
    pub path: PathBuf,
    /// What the user named ([`InputSpec`]): what stages that read the recording again open.
    pub input: InputSpec,
    /// The image channel read.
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
    /// The scene-attribute vectors of the kept frames, when read.
    pub attributes: Option<Attributes>,
    /// The descriptors of the kept frames, when a run uses descriptors (`--descriptor`).
    pub descriptors: Option<crate::descriptor::Descriptors>,
    /// How many messages the image channel has (before `--every` and skipped frames): the rows
    /// a `.npy` of descriptors in frame order has.
    pub channel_frames: usize,
    /// What was unusual about the recording (also logged as warnings): no summary, messages
    /// out of order, duplicate log times, skipped frames.
    pub warnings: Vec<String>,
    /// Wall time of reading and decoding, and of preprocessing.
    pub decode_time: std::time::Duration,
    /// See `decode_time`.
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
    /// The rectangle of each decoded frame kept before the resize (inclusive source pixels),
    /// when one applied ([`ReadOptions::source_crop`]).
    pub source_crop: Option<[usize; 4]>,
}

/// A frame that could not be decoded and was dropped (`--skip-bad-frames`).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct SkippedFrame {
    /// Index among the channel's frames after `--every`.
    pub index: usize,
    /// Its log time (ns).
    pub log_time: u64,
    /// Why it could not be decoded.
    pub reason: String,
    /// A video frame before the stream's first keyframe (not a bad frame: nothing to decode it
    /// from), or a video message without a picture.
    pub not_bad: bool,
}

impl SkippedFrame {
    /// A video frame before the stream's first keyframe, or a message without a picture: not a
    /// bad frame.
    pub fn before_keyframe(&self) -> bool {
        self.not_bad
    }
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
    /// (`--jpeg-scaled-decode`, [`image::decode_jpeg_scaled`]).
    pub jpeg_scaled_decode: bool,
    /// The largest frame decoded, in pixels (`--max-frame-pixels`; default
    /// [`image::DEFAULT_MAX_FRAME_PIXELS`]): a larger one is a bad frame, refused from its
    /// header before its pixels are allocated.
    pub max_frame_pixels: u64,
    /// The crop of each decoded frame before the resize ([`SourceCrop`]).
    pub source_crop: SourceCrop,
}

/// Which rectangle of each decoded frame a traversal keeps, before the resize to 64x32.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SourceCrop {
    /// The one the image channel records (`semseq.crop`, as `semseq import --crop` writes it),
    /// if any.
    #[default]
    Recorded,
    /// None: the whole frame, whatever the channel records.
    Whole,
    /// This rectangle `[x0, y0, x1, y1]`, inclusive source pixels, whatever the channel records.
    Rect([usize; 4]),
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
            max_frame_pixels: image::DEFAULT_MAX_FRAME_PIXELS,
            source_crop: SourceCrop::Recorded,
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
pub fn read_traversal(input: impl Into<InputSpec>, opts: &ReadOptions, pre: &PreprocessParams) -> Result<Traversal> {
    let input = input.into();
    let mut t = read_recording(&open_input(&input)?, opts, pre)?;
    t.input = input;
    Ok(t)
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
    let source_crop = source_crop(path, &channels[&image_id], opts.source_crop)?;
    // `semseq import VIDEO.mp4 --every N` stores every access unit and records N.
    let every = effective_every(path, &channels[&image_id], opts.every)?;
    let attr_channel = needed_attribute_channel(path, &channels, opts)?;
    let mut ids = vec![image_id];
    ids.extend(attr_channel.as_ref().map(|c| c.id));
    let (messages, mut notes) = rec.messages(&ids)?;
    for n in &notes {
        log::warn!("{n}");
    }
    let channel_frames = messages.iter().filter(|m| m.channel == image_id).count();
    let images: Vec<(u64, &[u8])> = messages
        .iter()
        .filter(|m| m.channel == image_id)
        .map(|m| (m.log_time, m.data.as_slice()))
        .step_by(every)
        .collect();
    if images.is_empty() {
        return Err(Error::NoFrames { path: path.to_path_buf(), topic: image_topic });
    }
    if opts.jpeg_scaled_decode && source_crop.is_some() {
        log::warn!(
            "{}: JPEG frames decoded at full scale: the source crop is given in full-size pixels",
            crate::display::display_path(path)
        );
    }
    let results = if schema.is_video() {
        let units: Vec<(u64, &[u8])> =
            messages.iter().filter(|m| m.channel == image_id).map(|m| (m.log_time, m.data.as_slice())).collect();
        decode_video(path, &image_topic, schema, &units, (opts, every), source_crop, pre)?
    } else {
        decode_in_parallel(path, schema, &images, opts, source_crop, pre)
    };
    let results = crop_fits(path, &image_topic, opts.source_crop, results)?;
    let decoded = keep_decoded(path, &image_topic, &images, results, opts.skip_bad_frames)?;
    if let Some(note) = skipped_note(path, &decoded.skipped, images.len()) {
        log::warn!("{note}");
        notes.push(note);
    }
    let source_size = check_decoded(path, &image_topic, &images, &decoded)?;
    let (decode_time, preprocess_time) = split_wall_time(clock.elapsed(), &decoded.frames);
    let (mut kept, skipped) = Kept::from_decoded(decoded, &images);
    let attributes = match attr_channel {
        None => None,
        Some(ch) => Some(pair_attributes(rec, &ch, &messages, opts, &mut kept, &mut notes)?),
    };
    let (images, normalised) = kept.processed.into_iter().unzip();
    Ok(Traversal {
        path: path.to_path_buf(),
        input: InputSpec::file(path),
        image_topic,
        log_times: kept.log_times,
        header_times: kept.header_times,
        source_size,
        images,
        normalised,
        attributes,
        descriptors: None,
        channel_frames,
        warnings: notes,
        decode_time,
        preprocess_time,
        recorded_index: kept.recorded_index,
        skipped,
        every,
        max_frame_pixels: opts.max_frame_pixels,
        source_crop,
    })
}

/// The source crop a read applies: `setting`, or the image channel's `semseq.crop` metadata
/// (an error naming the channel when that is not `x0,y0,x1,y1`).
fn source_crop(path: &Path, channel: &mcap::Channel, setting: SourceCrop) -> Result<Option<[usize; 4]>> {
    match setting {
        SourceCrop::Whole => Ok(None),
        SourceCrop::Rect(r) => Ok(Some(r)),
        SourceCrop::Recorded => {
            let Some(text) = channel.metadata.get(crate::format::CROP_METADATA) else { return Ok(None) };
            let v: Option<Vec<usize>> = text.split(',').map(|x| x.trim().parse().ok()).collect();
            let rect = v.and_then(|v| <[usize; 4]>::try_from(v).ok()).filter(|[x0, y0, x1, y1]| x0 <= x1 && y0 <= y1);
            rect.map(Some).ok_or_else(|| Error::Damaged {
                path: path.to_path_buf(),
                reason: format!(
                    "channel {}: metadata {} = {text:?} is not x0,y0,x1,y1",
                    channel.topic,
                    crate::format::CROP_METADATA
                ),
            })
        }
    }
}

/// The attribute channel [`read_recording`] reads: the one `opts` names or finds, when the
/// method needs attributes (an error when it needs them and there is none).
fn needed_attribute_channel<'c>(
    path: &Path,
    channels: &BTreeMap<u16, Arc<mcap::Channel<'c>>>,
    opts: &ReadOptions,
) -> Result<Option<Arc<mcap::Channel<'c>>>> {
    let attr_channel = attribute_channel(path, channels, opts.attribute_topic.as_deref())?;
    if opts.need_attributes && attr_channel.is_none() {
        return Err(Error::NoAttributeChannel { path: path.to_path_buf(), method: opts.method_name.clone() });
    }
    Ok(attr_channel.filter(|_| opts.need_attributes))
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

/// Decode and preprocess the frames (log time, message data) in parallel, with a progress bar:
/// one result per frame, in order, a frame's error as text.
fn decode_in_parallel(
    path: &Path,
    schema: ImageSchema,
    images: &[(u64, &[u8])],
    opts: &ReadOptions,
    source_crop: Option<[usize; 4]>,
    pre: &PreprocessParams,
) -> Vec<std::result::Result<Frame, FrameError>> {
    // A scaled JPEG decode changes the frame's geometry, which a source crop is given in.
    let jpeg_min_size = (opts.jpeg_scaled_decode && source_crop.is_none()).then_some((pre.width, pre.height));
    let progress =
        crate::progress::bar(images.len() as u64, &format!("decoding {}", crate::display::display_path(path)));
    // Decoded and preprocessed frame by frame: a full-resolution frame lives only until its
    // 64x32 results are made, so memory is threads x one frame, not the whole traversal.
    let results = images
        .par_iter()
        .map(|&(_, data)| {
            let start = std::time::Instant::now();
            let decoded = image::decode_with(schema, data, jpeg_min_size, opts.max_frame_pixels);
            let r = decoded
                .map_err(FrameError::Decode)
                .and_then(|d| processed(d.header_time, d.image, start.elapsed(), source_crop, pre));
            progress.inc(1);
            r
        })
        .collect();
    progress.finish_and_clear();
    results
}

/// A decoded frame cropped (`source_crop`) and preprocessed: the [`Frame`] a traversal keeps;
/// `decode` is the time its decoding took.
fn processed(
    header_time: Option<u64>,
    decoded: GreyImage,
    decode: std::time::Duration,
    source_crop: Option<[usize; 4]>,
    pre: &PreprocessParams,
) -> std::result::Result<Frame, FrameError> {
    let start = std::time::Instant::now();
    let size = (decoded.width, decoded.height);
    let frame = match source_crop {
        Some(rect) => crate::preprocess::crop_source(decoded, rect).map_err(FrameError::Crop)?,
        None => decoded,
    };
    let (image, normalised) = preprocess_owned(frame, pre);
    Ok(Frame { header_time, size, image, normalised, decode, preprocess: start.elapsed() })
}

/// Decode a video channel's access units `units` (every message, in log-time order) in sequence
/// on one thread ([`crate::input::video`]) and preprocess every `every`-th frame on the others:
/// one result per kept frame (message `k * every`), in order. Only the kept frames' small
/// results stay; a full frame lives until its preprocessing is done. Frames before the first
/// keyframe are [`FrameError::BeforeKeyframe`]; after an access unit that cannot be decoded the
/// decoder starts again at the next keyframe, and the frames in between are lost (errors).
/// Refused: a codec other than H.264 and AV1 (the first access unit's `format`), and what
/// [`crate::input::video::DecodeError::Unsupported`] names.
fn decode_video(
    path: &Path,
    topic: &str,
    schema: ImageSchema,
    units: &[(u64, &[u8])],
    (opts, every): (&ReadOptions, usize),
    source_crop: Option<[usize; 4]>,
    pre: &PreprocessParams,
) -> Result<Vec<std::result::Result<Frame, FrameError>>> {
    // An error about access unit i: frame i / every when --every keeps it, else named by its
    // place among the messages.
    let bad = |i: usize, reason: String| Error::BadFrame {
        path: path.to_path_buf(),
        topic: topic.to_string(),
        index: i / every,
        log_time: units[i].0,
        reason: if i.is_multiple_of(every) {
            reason
        } else {
            format!("access unit {i} (between kept frames: 1 in {every} is kept): {reason}")
        },
    };
    let codec = check_codec(schema, units, &bad)?;
    let bar = crate::progress::bar(units.len() as u64, &format!("decoding {}", crate::display::display_path(path)));
    let (tx, rx) = std::sync::mpsc::sync_channel::<KeptLuma>(8);
    let stream = VideoStream {
        schema,
        codec,
        units,
        every,
        max_pixels: opts.max_frame_pixels,
        stop_at_bad: !opts.skip_bad_frames,
    };
    let (frames, errors) = std::thread::scope(|scope| {
        let decoder = scope.spawn(|| stream.decode(tx, &bar, &bad));
        let frames: Vec<(usize, std::result::Result<Frame, FrameError>)> = rx
            .into_iter()
            .par_bridge()
            .map(|(k, header, grey, decode)| (k, processed(header, grey, decode, source_crop, pre)))
            .collect();
        (frames, decoder.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic)))
    });
    bar.finish_and_clear();
    let mut results: Vec<Option<std::result::Result<Frame, FrameError>>> =
        (0..units.len().div_ceil(every)).map(|_| None).collect();
    for (k, r) in frames.into_iter().chain(errors?.into_iter().map(|(k, e)| (k, Err(e)))) {
        results[k] = Some(r);
    }
    // Kept frames after a bad one that stopped the decoding (without --skip-bad-frames, where
    // that bad frame is the error) have no result.
    Ok(results.into_iter().map(|r| r.unwrap_or(Err(FrameError::Decode("not decoded".into())))).collect())
}

/// A kept video frame on its way to preprocessing: (kept index, header time, grey image, time
/// its decoding took).
type KeptLuma = (usize, Option<u64>, GreyImage, std::time::Duration);

/// The codec of a video channel: that of its first readable access unit
/// ([`crate::input::video::stream_codec`]); refused when semseq does not decode it (or it names
/// none). H.264 for a channel none of whose messages can be read (each is then a bad frame).
pub(crate) fn check_codec(
    schema: ImageSchema,
    units: &[(u64, &[u8])],
    bad: &dyn Fn(usize, String) -> Error,
) -> Result<crate::input::video::Codec> {
    match crate::input::video::stream_codec(schema, units.iter().map(|u| u.1)) {
        Ok(codec) => Ok(codec.map_or(crate::input::video::Codec::H264, |(_, c)| c)),
        Err((i, reason)) => Err(bad(i, reason)),
    }
}

/// A video channel's access units as [`decode_video`] decodes them.
struct VideoStream<'a> {
    schema: ImageSchema,
    codec: crate::input::video::Codec,
    units: &'a [(u64, &'a [u8])],
    every: usize,
    max_pixels: u64,
    /// Stop at the first bad access unit of a kept frame (it is the run's error).
    stop_at_bad: bool,
}

impl VideoStream<'_> {
    /// Every access unit in order, the kept frames sent to `frames`; returns the kept frames
    /// that gave none, with why.
    fn decode(
        &self,
        frames: std::sync::mpsc::SyncSender<KeptLuma>,
        progress: &indicatif::ProgressBar,
        bad: &dyn Fn(usize, String) -> Error,
    ) -> Result<Vec<(usize, FrameError)>> {
        use crate::input::video::{grey_of, DecodeError, Decoded, VideoDecoder};
        let mut d = VideoDecoder::new(self.codec).map_err(|e| bad(0, e))?;
        // The access unit the decoder last failed on, and why, until it decodes again.
        let mut lost: Option<(usize, String)> = None;
        let mut errors: Vec<(usize, FrameError)> = Vec::new();
        for (i, &(_, data)) in self.units.iter().enumerate() {
            progress.inc(1);
            let start = std::time::Instant::now();
            let out = match self.schema.access_unit(data).expect("a video schema") {
                Ok(au) => d.decode(&au.data).map(|f| (f, au.header_time)),
                Err(reason) => Err(DecodeError::Bad(reason)),
            };
            let keep = i.is_multiple_of(self.every);
            let error = match out {
                Ok((Decoded::Frame(luma), header)) => {
                    if let Some(e) =
                        crate::input::image::over_budget(luma.width as u64, luma.height as u64, self.max_pixels)
                    {
                        return Err(bad(i, e));
                    }
                    lost = None;
                    let grey = grey_of(luma, d.full_range());
                    if keep && frames.send((i / self.every, header, grey, start.elapsed())).is_err() {
                        break;
                    }
                    continue;
                }
                Ok((Decoded::NoPicture, _)) => FrameError::NoPicture,
                Ok((Decoded::BeforeKeyframe, _)) => match &lost {
                    Some((at, why)) => FrameError::Decode(format!(
                        "lost: the stream decodes again from the keyframe after access unit {at}, which could not be \
                         decoded ({why})"
                    )),
                    None => FrameError::BeforeKeyframe,
                },
                Err(DecodeError::Unsupported(reason)) => return Err(bad(i, reason)),
                Err(DecodeError::Bad(reason)) => {
                    // Start again at the next keyframe.
                    d = VideoDecoder::new(self.codec).map_err(|e| bad(i, e))?;
                    lost = Some((i, reason.clone()));
                    if !keep {
                        continue;
                    }
                    if self.stop_at_bad {
                        errors.push((i / self.every, FrameError::Decode(reason)));
                        break;
                    }
                    FrameError::Decode(reason)
                }
            };
            if keep {
                errors.push((i / self.every, error));
            }
        }
        Ok(errors)
    }
}

/// Why a frame gave no [`Frame`].
enum FrameError {
    /// It could not be decoded: a bad frame (`skip_bad_frames` may drop it).
    Decode(String),
    /// The source crop does not fit it: a setting (or the channel's metadata) to correct.
    Crop(String),
    /// A video frame before the stream's first keyframe: skipped, and reported.
    BeforeKeyframe,
    /// A video message without a picture (parameter sets on their own): skipped, and reported.
    NoPicture,
}

/// Why a frame is not kept, once a source crop that does not fit has been reported.
enum Unkept {
    /// It could not be decoded (`skip_bad_frames` may drop it).
    Bad(String),
    /// A video frame before the stream's first keyframe, or a message without a picture:
    /// always skipped, and reported (the reason).
    BeforeKeyframe(String),
}

/// The reason [`SkippedFrame`] gives for a frame before the first keyframe.
const BEFORE_KEYFRAME: &str = "before the video stream's first keyframe";

/// The decode results with a crop that does not fit the frames turned into the error it is:
/// not a bad frame but a rectangle to correct, named with where it came from.
fn crop_fits(
    path: &Path,
    topic: &str,
    setting: SourceCrop,
    results: Vec<std::result::Result<Frame, FrameError>>,
) -> Result<Vec<std::result::Result<Frame, Unkept>>> {
    use crate::setting::Setting;
    if let Some(reason) = results.iter().find_map(|r| match r {
        Err(FrameError::Crop(reason)) => Some(reason.clone()),
        _ => None,
    }) {
        let at = format!("{}: ", crate::display::display_path(path));
        let m = match setting {
            SourceCrop::Recorded => crate::msg![
                at,
                reason,
                format!("; it is recorded as {} on {topic}: give ", crate::format::CROP_METADATA),
                Setting::SourceCrop,
                " none, or another rectangle"
            ],
            _ => crate::msg![at, reason, "; give another ", Setting::SourceCrop],
        };
        return Err(Error::InvalidSetting(m));
    }
    Ok(results
        .into_iter()
        .map(|r| {
            r.map_err(|e| match e {
                FrameError::Decode(reason) | FrameError::Crop(reason) => Unkept::Bad(reason),
                FrameError::BeforeKeyframe => Unkept::BeforeKeyframe(BEFORE_KEYFRAME.into()),
                FrameError::NoPicture => {
                    Unkept::BeforeKeyframe("a video message without a picture (parameter sets only)".into())
                }
            })
        })
        .collect())
}

/// The frames that decoded, and those dropped (`--skip-bad-frames`).
struct Decoded {
    frames: Vec<Frame>,
    /// For each frame, its index among the channel's frames after `--every`.
    recorded_index: Vec<usize>,
    skipped: Vec<SkippedFrame>,
}

/// Keep the frames that decoded; a frame that did not is dropped with `skip_bad_frames`, else
/// an error.
fn keep_decoded(
    path: &Path,
    topic: &str,
    images: &[(u64, &[u8])],
    results: Vec<std::result::Result<Frame, Unkept>>,
    skip_bad_frames: bool,
) -> Result<Decoded> {
    let mut decoded = Decoded {
        frames: Vec::with_capacity(images.len()),
        recorded_index: Vec::with_capacity(images.len()),
        skipped: Vec::new(),
    };
    for (index, (r, &(log_time, _))) in results.into_iter().zip(images).enumerate() {
        match r {
            Ok(d) => {
                decoded.frames.push(d);
                decoded.recorded_index.push(index);
            }
            Err(Unkept::BeforeKeyframe(reason)) => {
                decoded.skipped.push(SkippedFrame { index, log_time, reason, not_bad: true })
            }
            Err(Unkept::Bad(reason)) if skip_bad_frames => {
                decoded.skipped.push(SkippedFrame { index, log_time, reason, not_bad: false })
            }
            Err(Unkept::Bad(reason)) => {
                return Err(Error::BadFrame {
                    path: path.to_path_buf(),
                    topic: topic.to_string(),
                    index,
                    log_time,
                    reason: format!(
                        "{reason} ({} drops such frames)",
                        crate::msg![crate::setting::Setting::SkipBadFrames].worded()
                    ),
                })
            }
        }
    }
    Ok(decoded)
}

/// The warning for the frames skipped (none when none were): video frames before the first
/// keyframe, video messages without a picture, and the bad frames `--skip-bad-frames` dropped.
fn skipped_note(path: &Path, skipped: &[SkippedFrame], frames: usize) -> Option<String> {
    let at = crate::display::display_path(path);
    let lead = skipped.iter().take_while(|s| s.reason == BEFORE_KEYFRAME).count();
    let mut notes = Vec::new();
    if lead > 0 {
        notes.push(format!(
            "{at}: skipped the first {lead} of {frames} frames, {BEFORE_KEYFRAME} (log times {} to {} ns)",
            skipped[0].log_time,
            skipped[lead - 1].log_time
        ));
    }
    let pictureless = skipped[lead..].iter().filter(|s| s.not_bad).count();
    if pictureless > 0 {
        notes.push(format!("{at}: skipped {pictureless} video messages without a picture (parameter sets only)"));
    }
    let bad: Vec<&SkippedFrame> = skipped[lead..].iter().filter(|s| !s.not_bad).collect();
    if !bad.is_empty() {
        let first: Vec<String> = bad
            .iter()
            .take(3)
            .map(|s| format!("frame {} at log time {} ns: {}", s.index, s.log_time, s.reason))
            .collect();
        notes.push(format!(
            "{at}: skipped {} of {} frames that could not be decoded ({}), e.g. {}",
            bad.len(),
            frames,
            crate::msg![crate::setting::Setting::SkipBadFrames].worded(),
            first.join("; ")
        ));
    }
    (!notes.is_empty()).then(|| notes.join("; "))
}

/// The recorded frame size (width, height): at least one frame decoded, all of one size.
fn check_decoded(path: &Path, topic: &str, images: &[(u64, &[u8])], decoded: &Decoded) -> Result<(usize, usize)> {
    let Some(first) = decoded.frames.first().map(|d| d.size) else {
        return Err(Error::BadFrame {
            path: path.to_path_buf(),
            topic: topic.to_string(),
            index: 0,
            log_time: images[0].0,
            reason: format!("none of the {} frames can be decoded: {}", images.len(), decoded.skipped[0].reason),
        });
    };
    if let Some((index, d)) = decoded.frames.iter().enumerate().find(|(_, d)| d.size != first) {
        return Err(Error::FrameSizeMismatch { path: path.to_path_buf(), index, first, other: d.size });
    }
    Ok(first)
}

/// Decoding and preprocessing ran interleaved: the wall time is split between them in
/// proportion to the time the frames spent in each. Returns (decode, preprocess).
fn split_wall_time(wall: std::time::Duration, frames: &[Frame]) -> (std::time::Duration, std::time::Duration) {
    let (in_decode, in_preprocess): (std::time::Duration, std::time::Duration) =
        frames.iter().fold(Default::default(), |(a, b), f| (a + f.decode, b + f.preprocess));
    let total = (in_decode + in_preprocess).as_secs_f64();
    let decode_time = if total > 0.0 { wall.mul_f64(in_decode.as_secs_f64() / total) } else { wall };
    (decode_time, wall.saturating_sub(decode_time))
}

/// The kept frames as a traversal holds them, column by column.
struct Kept {
    log_times: Vec<u64>,
    header_times: Vec<Option<u64>>,
    recorded_index: Vec<usize>,
    /// (grey image after resize and crop, patch-normalised image).
    processed: Vec<(GreyImage, Vec<u8>)>,
}

impl Kept {
    /// The columns of the decoded frames, and the frames skipped.
    fn from_decoded(decoded: Decoded, images: &[(u64, &[u8])]) -> (Kept, Vec<SkippedFrame>) {
        let kept = Kept {
            log_times: decoded.recorded_index.iter().map(|&i| images[i].0).collect(),
            header_times: decoded.frames.iter().map(|d| d.header_time).collect(),
            recorded_index: decoded.recorded_index,
            processed: decoded.frames.into_iter().map(|f| (f.image, f.normalised)).collect(),
        };
        (kept, decoded.skipped)
    }

    /// Keep only the first `keep` frames.
    fn truncate(&mut self, keep: usize) {
        self.log_times.truncate(keep);
        self.header_times.truncate(keep);
        self.recorded_index.truncate(keep);
        self.processed.truncate(keep);
    }
}

/// The step between kept messages of the image channel `channel`: `--every` (`every`, at
/// least 1) times the N that `semseq import VIDEO.mp4 --every N` recorded on it
/// ([`recorded_every`]); an error when the product overflows.
pub(crate) fn effective_every(path: &Path, channel: &mcap::Channel, every: usize) -> Result<usize> {
    every.max(1).checked_mul(recorded_every(path, channel)?).ok_or_else(|| Error::Damaged {
        path: path.to_path_buf(),
        reason: format!(
            "channel {}: metadata {} times --every {every} is too large",
            channel.topic,
            crate::format::EVERY_METADATA
        ),
    })
}

/// The `--every N` that `semseq import VIDEO.mp4` recorded on the image channel
/// ([`crate::format::EVERY_METADATA`]), 1 when there is none; an error naming the channel when it
/// is not a whole number of at least 1.
fn recorded_every(path: &Path, channel: &mcap::Channel) -> Result<usize> {
    let Some(text) = channel.metadata.get(crate::format::EVERY_METADATA) else { return Ok(1) };
    text.trim().parse::<usize>().ok().filter(|&n| n >= 1).ok_or_else(|| Error::Damaged {
        path: path.to_path_buf(),
        reason: format!(
            "channel {}: metadata {} = {text:?} is not a whole number of at least 1",
            channel.topic,
            crate::format::EVERY_METADATA
        ),
    })
}

/// Pair the attribute vectors of `ch` with the kept frames; in a cut-off file, the last frames
/// whose vectors were lost with the rest of their chunk are dropped (with a warning).
fn pair_attributes(
    rec: &Recording,
    ch: &mcap::Channel,
    messages: &[RawMessage],
    opts: &ReadOptions,
    kept: &mut Kept,
    notes: &mut Vec<String>,
) -> Result<Attributes> {
    let path = rec.path();
    let (log_times, header_times) = (&kept.log_times, &kept.header_times);
    let paired =
        read_attributes(path, ch, messages, log_times, header_times, opts.attribute_transform, rec.is_truncated())?;
    if let Some(n) = paired.note {
        log::warn!("{n}");
        notes.push(n);
    }
    if paired.dropped > 0 {
        let keep = kept.log_times.len() - paired.dropped;
        let note = format!(
            "{}: the recording is cut off: dropped the last {} of {} frames (from log time {} ns), whose attribute vectors are in the lost part",
            crate::display::display_path(path),
            paired.dropped,
            kept.log_times.len(),
            kept.log_times[keep]
        );
        log::warn!("{note}");
        notes.push(note);
        kept.truncate(keep);
    }
    Ok(paired.attributes)
}

/// The image messages of one channel (chosen as [`read_traversal`] chooses it), in log-time
/// order, not decoded: every message, before `--every`.
pub struct ImageMessages {
    /// The channel's topic.
    pub topic: String,
    /// How its messages are decoded.
    pub schema: ImageSchema,
    /// Its messages (only this channel's), in log-time order.
    pub messages: Vec<RawMessage>,
}

/// Every message of the traversal's image channel, read again from its recording, and the
/// index among them of each kept frame (in frame order): what a video stream is decoded from
/// (every access unit, [`crate::attributes::model_outputs`]). An error when the recording changed
/// since the traversal was read.
pub fn reread_frames(traversal: &Traversal) -> Result<(ImageMessages, Vec<usize>)> {
    let opts = ReadOptions { image_topic: Some(traversal.image_topic.clone()), ..ReadOptions::default() };
    let all = read_image_messages(&traversal.input, &opts)?;
    // Frame k of the traversal is message recorded_index[k] * every of the channel.
    let wanted: Vec<usize> = traversal.recorded_index.iter().map(|&i| i * traversal.every).collect();
    let same = wanted.len() == traversal.log_times.len()
        && wanted.iter().zip(&traversal.log_times).all(|(&i, &t)| all.messages.get(i).is_some_and(|m| m.log_time == t));
    if !same {
        return Err(Error::InvalidParameter(format!(
            "{}: the frames of {} changed while it was read",
            crate::display::display_path(&traversal.path),
            traversal.image_topic
        )));
    }
    Ok((all, wanted))
}

/// [`image_messages`] of the recording at `path`: what re-reads a traversal's frames in colour
/// (an attribute model's input, [`crate::attributes::ModelSource`], `semseq attributes`).
pub fn read_image_messages(input: &InputSpec, opts: &ReadOptions) -> Result<ImageMessages> {
    image_messages(&open_input(input)?, opts)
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
