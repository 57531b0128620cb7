//! Where the reference traversal's scene attributes come from (the input of the HMM
//! segmentation, paper Section III-B).
//!
//! [`AttributeSource`] is the one interface: [`Recorded`] reads the `semseq.SceneAttributes`
//! channel of the recording (a CNN's scene-attribute probabilities, as in the paper);
//! [`ImageStatistics`] is a built-in stand-in computed from the grey frames, so that the semantic
//! method runs on recordings without attributes; [`ModelSource`] runs an ONNX image model
//! ([`crate::model`]) on the colour frames; [`FileSource`] reads the attribute channel of another
//! recording (what `semseq attributes` writes, [`crate::command::attributes`]).

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::input::image::{self, ImageSchema};
use crate::input::{Attributes, RawMessage, Traversal};
use crate::model::{Backend, ImageModel, Transform};
use crate::types::GreyImage;

/// A per-frame attribute vector for every frame of a traversal.
pub trait AttributeSource {
    /// Short name, as on the command line (`--attributes NAME`) and in the run metadata.
    fn name(&self) -> String;
    /// Names of the dimensions, when the source knows them before computing (the Rerun view
    /// names segments by them).
    fn labels(&self) -> Option<Vec<String>>;
    /// One vector per frame of `traversal`, frames x D, each value in [0, 1] for built-in sources.
    fn compute(&self, traversal: &Traversal) -> Result<Attributes>;
}

/// The `semseq.SceneAttributes` channel of the recording (read by [`crate::input`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct Recorded;

impl AttributeSource for Recorded {
    fn name(&self) -> String {
        "recorded".into()
    }
    fn labels(&self) -> Option<Vec<String>> {
        None // from the channel metadata, known only after reading
    }
    fn compute(&self, traversal: &Traversal) -> Result<Attributes> {
        traversal
            .attributes
            .clone()
            .ok_or_else(|| Error::NoAttributeChannel { path: traversal.path.clone(), method: "semantic".into() })
    }
}

/// Number of intensity histogram bins of [`ImageStatistics`].
pub const HISTOGRAM_BINS: usize = 8;
/// A pixel is an edge pixel when its gradient magnitude `|gx| + |gy|` is at least this.
pub const EDGE_THRESHOLD: f64 = 32.0;

/// A built-in stand-in for a CNN's scene attributes, computed from the grey frames after resize
/// and crop (before patch normalisation). It captures lighting and texture regimes (dark / bright,
/// flat / contrasty, smooth / textured, bright sky above a dark ground), not semantic place
/// categories. The 14 dimensions, each in [0, 1]:
///
/// - 0..8: intensity histogram, the fraction of pixels in each of 8 equal bins of 0..=255;
/// - 8: mean intensity / 255;
/// - 9: contrast, the standard deviation of intensity / 127.5 (the largest possible std);
/// - 10: gradient energy, the mean of `(|gx| + |gy|) / 510` over the pixels (forward differences,
///   0 at the last column / row);
/// - 11: edge density, the fraction of pixels with `|gx| + |gy| >= 32`;
/// - 12, 13: mean intensity / 255 of the top and of the bottom half of the frame.
#[derive(Debug, Clone, Copy, Default)]
pub struct ImageStatistics;

impl ImageStatistics {
    /// D, the length of every vector.
    pub const DIMS: usize = HISTOGRAM_BINS + 6;

    /// The descriptor of one frame.
    pub fn describe(img: &GreyImage) -> Vec<f64> {
        let (w, h) = (img.width, img.height);
        let n = (w * h).max(1) as f64;
        let px = |x: usize, y: usize| img.pixels[y * w + x] as f64;
        let mut out = vec![0.0; Self::DIMS];
        let (mut sum, mut sq) = (0.0, 0.0);
        for &p in &img.pixels {
            out[p as usize * HISTOGRAM_BINS / 256] += 1.0;
            sum += p as f64;
            sq += (p as f64) * (p as f64);
        }
        out[..HISTOGRAM_BINS].iter_mut().for_each(|c| *c /= n);
        let mean = sum / n;
        let var = (sq / n - mean * mean).max(0.0);
        out[HISTOGRAM_BINS] = mean / 255.0;
        out[HISTOGRAM_BINS + 1] = (var.sqrt() / 127.5).min(1.0);
        let (mut energy, mut edges) = (0.0, 0.0);
        for y in 0..h {
            for x in 0..w {
                let gx = if x + 1 < w { (px(x + 1, y) - px(x, y)).abs() } else { 0.0 };
                let gy = if y + 1 < h { (px(x, y + 1) - px(x, y)).abs() } else { 0.0 };
                energy += gx + gy;
                if gx + gy >= EDGE_THRESHOLD {
                    edges += 1.0;
                }
            }
        }
        out[HISTOGRAM_BINS + 2] = energy / n / 510.0;
        out[HISTOGRAM_BINS + 3] = edges / n;
        let half = |rows: std::ops::Range<usize>| {
            let count = (rows.len() * w).max(1) as f64;
            rows.flat_map(|y| (0..w).map(move |x| (x, y))).map(|(x, y)| px(x, y)).sum::<f64>() / count / 255.0
        };
        let top = h.div_ceil(2);
        out[HISTOGRAM_BINS + 4] = half(0..top);
        out[HISTOGRAM_BINS + 5] = if h > 1 { half(top..h) } else { out[HISTOGRAM_BINS + 4] };
        out
    }

    /// The names of the 14 dimensions.
    pub fn dimension_labels() -> Vec<String> {
        let step = 256 / HISTOGRAM_BINS;
        let mut l: Vec<String> =
            (0..HISTOGRAM_BINS).map(|b| format!("intensity {}-{}", b * step, (b + 1) * step - 1)).collect();
        l.extend(
            ["mean intensity", "contrast", "gradient energy", "edge density", "top brightness", "bottom brightness"]
                .map(String::from),
        );
        l
    }
}

impl AttributeSource for ImageStatistics {
    fn name(&self) -> String {
        "image-statistics".into()
    }
    fn labels(&self) -> Option<Vec<String>> {
        Some(Self::dimension_labels())
    }
    fn compute(&self, traversal: &Traversal) -> Result<Attributes> {
        use rayon::prelude::*;
        let rows: Vec<Vec<f64>> = traversal.images.par_iter().map(Self::describe).collect();
        Ok(Attributes {
            topic: format!("({})", self.name()),
            dims: Self::DIMS,
            labels: self.labels(),
            values: rows.concat(),
            model: None,
        })
    }
}

/// An ONNX scene-attribute model run on the traversal's colour frames (`--attributes
/// model:MODEL.onnx`): the recording is read again for the colour pixels of the kept frames.
pub struct ModelSource {
    /// The loaded model with its manifest (input size, normalisation, transform, labels).
    pub model: ImageModel,
}

impl AttributeSource for ModelSource {
    fn name(&self) -> String {
        format!("model:{}", self.model.file_name())
    }
    fn labels(&self) -> Option<Vec<String>> {
        self.model.labels.clone()
    }
    fn compute(&self, traversal: &Traversal) -> Result<Attributes> {
        let (images, wanted) = crate::input::traversal::reread_frames(traversal)?;
        let m = &self.model;
        let outputs = model_outputs(m, &traversal.path, &images, &wanted, traversal.max_frame_pixels, "attributes")?;
        let raw = every_frame(outputs, &wanted, &images, &traversal.path)?;
        let frames: Vec<&RawMessage> = wanted.iter().map(|&i| &images.messages[i]).collect();
        let values = crate::model::finish_outputs(raw, m.transform, m.dims).map_err(bad_model_output(
            m,
            &traversal.path,
            &frames,
        ))?;
        Ok(Attributes {
            topic: format!("({})", self.name()),
            dims: values.first().map_or(0, |v| v.len()),
            labels: self.model.labels.clone(),
            values: values.concat(),
            model: Some((self.model.file_name(), self.model.sha256.clone())),
        })
    }
}

/// The error of a check of `model`'s outputs on `frames` of the recording `path` (`(frame,
/// reason)`, as [`crate::model::finish_outputs`] gives it): names the file, the frame, its log
/// time and the model.
pub fn bad_model_output<'a>(
    model: &'a ImageModel,
    path: &'a Path,
    frames: &'a [&RawMessage],
) -> impl Fn((usize, String)) -> Error + 'a {
    move |(k, reason)| Error::BadModelOutput {
        path: path.to_path_buf(),
        index: k,
        log_time: frames[k].log_time,
        reason: format!("model {}: {reason}", model.file_name()),
    }
}

/// Decode `frames` to colour and run `model` on them (batches in parallel, a progress bar
/// labelled `what`): the raw outputs of each frame.
pub fn run_model_raw(
    model: &ImageModel,
    path: &Path,
    topic: &str,
    schema: ImageSchema,
    frames: &[&RawMessage],
    max_frame_pixels: u64,
    what: &str,
) -> Result<Vec<Vec<f32>>> {
    let progress = crate::progress::bar(
        frames.len() as u64,
        &format!("{what} {} on {}", model.file_name(), crate::display::file_name(path)),
    );
    let decode = |k: usize| {
        let m = frames[k];
        image::decode_colour(schema, &m.data, max_frame_pixels).map(|c| (c.rgb, c.width, c.height)).map_err(|reason| {
            Error::BadFrame {
                path: path.to_path_buf(),
                topic: topic.to_string(),
                index: k,
                log_time: m.log_time,
                reason,
            }
        })
    };
    let raw = crate::model::infer_frames(model, frames.len(), decode, &progress)?;
    progress.finish_and_clear();
    Ok(raw)
}

/// `model`'s raw outputs on the messages `wanted` (indices into `images.messages`, every message
/// of the channel, in order): `(index, outputs)` per frame. Image messages are decoded one at a
/// time ([`run_model_raw`]), each wanted one giving outputs. A video stream is decoded in order
/// from its first keyframe ([`run_model_video`]); a wanted message that gives no picture (before
/// the first keyframe, parameter sets alone) has no outputs.
pub fn model_outputs(
    model: &ImageModel,
    path: &Path,
    images: &crate::input::ImageMessages,
    wanted: &[usize],
    max_frame_pixels: u64,
    what: &str,
) -> Result<Vec<(usize, Vec<f32>)>> {
    if images.schema.is_video() {
        return run_model_video(model, path, images, wanted, max_frame_pixels, what);
    }
    let frames: Vec<&RawMessage> = wanted.iter().map(|&i| &images.messages[i]).collect();
    let raw = run_model_raw(model, path, &images.topic, images.schema, &frames, max_frame_pixels, what)?;
    Ok(wanted.iter().copied().zip(raw).collect())
}

/// The outputs of [`model_outputs`] when each of the `wanted` frames must have them (a
/// traversal's kept frames, which all decoded when it was read): in frame order, or an error
/// naming the first frame without.
pub fn every_frame(
    outputs: Vec<(usize, Vec<f32>)>,
    wanted: &[usize],
    images: &crate::input::ImageMessages,
    path: &Path,
) -> Result<Vec<Vec<f32>>> {
    if let Some(k) = (0..wanted.len()).find(|&k| outputs.get(k).is_none_or(|o| o.0 != wanted[k])) {
        return Err(Error::BadFrame {
            path: path.to_path_buf(),
            topic: images.topic.clone(),
            index: k,
            log_time: images.messages[wanted[k]].log_time,
            reason: "gave no picture when read again for the model (the recording changed?)".into(),
        });
    }
    Ok(outputs.into_iter().map(|o| o.1).collect())
}

/// A decoded colour frame on its way to the model: (message index, RGB, width, height).
type ColourFrame = (usize, Vec<u8>, usize, usize);

/// A model's outputs on some frames: (message index, outputs) each.
type Outputs = Vec<(usize, Vec<f32>)>;

/// [`model_outputs`] of a video stream: one thread decodes the access units up to the last
/// wanted one in order (as the traversal reader does: after one that cannot be decoded, from the
/// next keyframe), the wanted frames go in batches to the model on the others. Only the
/// frames in flight are held. An access unit that cannot be decoded is an error when it is
/// wanted.
pub fn run_model_video(
    model: &ImageModel,
    path: &Path,
    images: &crate::input::ImageMessages,
    wanted: &[usize],
    max_frame_pixels: u64,
    what: &str,
) -> Result<Vec<(usize, Vec<f32>)>> {
    use rayon::iter::{ParallelBridge, ParallelIterator};
    let Some(&last) = wanted.last() else { return Ok(Vec::new()) };
    let units = &images.messages[..=last];
    let bad = |i: usize, reason: String| Error::BadFrame {
        path: path.to_path_buf(),
        topic: images.topic.clone(),
        index: i,
        log_time: units[i].log_time,
        reason,
    };
    let timed: Vec<(u64, &[u8])> = units.iter().map(|m| (m.log_time, m.data.as_slice())).collect();
    crate::input::traversal::check_codec(images.schema, &timed, &bad)?;
    let progress = crate::progress::bar(
        wanted.len() as u64,
        &format!("{what} {} on {}", model.file_name(), crate::display::file_name(path)),
    );
    let (tx, rx) = std::sync::mpsc::sync_channel::<ColourFrame>(2 * model.batch);
    let decode = move || -> Result<()> {
        // A send fails once the model has stopped (an error there): stop decoding too.
        let send = |i, rgb, w, h| Ok(tx.send((i, rgb, w, h)).is_ok());
        crate::input::video::for_each_colour_frame(images.schema, units, wanted, max_frame_pixels, send)
            .map_err(|(i, reason)| bad(i, reason))
    };
    let batch = model.batch;
    let batches = std::iter::from_fn(move || {
        let b: Vec<ColourFrame> = rx.iter().take(batch).collect();
        (!b.is_empty()).then_some(b)
    });
    let infer = |b: Vec<ColourFrame>| -> Result<Outputs> {
        let index: Vec<usize> = b.iter().map(|f| f.0).collect();
        let inputs: Vec<Vec<f32>> = b.into_iter().map(|(_, rgb, w, h)| model.input_tensor(&rgb, w, h)).collect();
        let out = model.run_batch(&inputs)?;
        progress.inc(index.len() as u64);
        Ok(index.into_iter().zip(out).collect())
    };
    let (decoded, inferred) = std::thread::scope(|scope| {
        let decoder = scope.spawn(decode);
        let inferred: Result<Vec<Outputs>> = batches.par_bridge().map(infer).collect();
        (decoder.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic)), inferred)
    });
    progress.finish_and_clear();
    decoded?;
    let mut out: Outputs = inferred?.into_iter().flatten().collect();
    out.sort_by_key(|o| o.0);
    Ok(out)
}

/// Scene attributes read from the attribute channel of another recording (`--attributes
/// ATTRS.mcap`), paired with the reference frames by log time, else header time.
#[derive(Debug, Clone)]
pub struct FileSource {
    /// The attribute recording (`ATTRS.mcap`).
    pub path: PathBuf,
    /// Its attribute topic (`--attribute-topic`); `None`: the channel with schema `semseq.SceneAttributes`.
    pub topic: Option<String>,
    /// How its recorded values become [0, 1] (`--attribute-transform`).
    pub transform: Transform,
}

impl AttributeSource for FileSource {
    fn name(&self) -> String {
        format!("file:{}", crate::display::file_name(&self.path))
    }
    fn labels(&self) -> Option<Vec<String>> {
        None
    }
    fn compute(&self, traversal: &Traversal) -> Result<Attributes> {
        crate::input::read_attribute_file(
            &self.path,
            self.topic.as_deref(),
            self.transform,
            &traversal.log_times,
            &traversal.header_times,
        )
    }
}

/// The attribute sources `--attributes` can name.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum SourceKind {
    /// The `semseq.SceneAttributes` channel (the default).
    #[default]
    Recorded,
    /// [`ImageStatistics`].
    ImageStatistics,
    /// `model:MODEL.onnx`: [`ModelSource`].
    Model(PathBuf),
    /// An MCAP with an attribute channel: [`FileSource`].
    File(PathBuf),
}

impl std::str::FromStr for SourceKind {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "recorded" => Ok(SourceKind::Recorded),
            "image-statistics" => Ok(SourceKind::ImageStatistics),
            _ => match s.strip_prefix("model:") {
                Some("") => Err("model: needs the path of an .onnx file, e.g. model:places365.onnx".into()),
                Some(p) => Ok(SourceKind::Model(PathBuf::from(p))),
                None if s.ends_with(".mcap") || Path::new(s).is_file() => Ok(SourceKind::File(PathBuf::from(s))),
                None => Err(format!(
                    "{s:?}: expected recorded, image-statistics, model:MODEL.onnx or an attribute recording ATTRS.mcap"
                )),
            },
        }
    }
}

impl SourceKind {
    /// The source, loading a model when it names one (`transform` overrides a model manifest's
    /// and applies to the values of an attribute file).
    pub fn source(
        &self,
        attribute_topic: Option<&str>,
        transform: Option<Transform>,
        backend: &Backend,
    ) -> Result<Box<dyn AttributeSource>> {
        Ok(match self {
            SourceKind::Recorded => Box::new(Recorded),
            SourceKind::ImageStatistics => Box::new(ImageStatistics),
            SourceKind::Model(p) => Box::new(ModelSource { model: ImageModel::load_with(p, transform, backend)? }),
            SourceKind::File(p) => Box::new(FileSource {
                path: p.clone(),
                topic: attribute_topic.map(String::from),
                transform: transform.unwrap_or_default(),
            }),
        })
    }
    /// The name in the run metadata, without loading anything.
    pub fn name(&self) -> String {
        match self {
            SourceKind::Recorded => "recorded".into(),
            SourceKind::ImageStatistics => "image-statistics".into(),
            SourceKind::Model(p) => format!("model:{}", crate::display::file_name(p)),
            SourceKind::File(p) => format!("file:{}", crate::display::file_name(p)),
        }
    }
    /// Whether the reference recording must carry an attribute channel.
    pub fn needs_channel(&self) -> bool {
        *self == SourceKind::Recorded
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(f: impl Fn(usize, usize) -> u8) -> GreyImage {
        let (w, h) = (64, 32);
        GreyImage::new(w, h, (0..w * h).map(|k| f(k % w, k / w)).collect())
    }

    fn dist(a: &[f64], b: &[f64]) -> f64 {
        a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
    }

    #[test]
    fn dark_bright_and_textured_frames_land_in_different_regions() {
        let dark = frame(|x, y| 10 + ((x + y) % 3) as u8);
        let dark2 = frame(|x, y| 12 + ((x * y) % 4) as u8);
        let bright = frame(|x, y| 240 - ((x + y) % 3) as u8);
        let textured = frame(|x, y| if (x / 2 + y / 2) % 2 == 0 { 30 } else { 220 });
        let [d, d2, b, t] = [&dark, &dark2, &bright, &textured].map(ImageStatistics::describe);
        for v in [&d, &d2, &b, &t] {
            assert_eq!(v.len(), ImageStatistics::DIMS);
            assert!(v.iter().all(|x| (0.0..=1.0).contains(x)), "{v:?}");
            assert!((v[..HISTOGRAM_BINS].iter().sum::<f64>() - 1.0).abs() < 1e-12);
        }
        // Each frame is nearer its own kind than any other kind.
        let within = dist(&d, &d2);
        for other in [&b, &t] {
            assert!(dist(&d, other) > 5.0 * within, "{within} vs {}", dist(&d, other));
        }
        assert!(dist(&b, &t) > 0.5);
        // What each dimension says.
        assert!(d[HISTOGRAM_BINS] < 0.1 && b[HISTOGRAM_BINS] > 0.9);
        assert_eq!(d[0], 1.0);
        assert_eq!(b[HISTOGRAM_BINS - 1], 1.0);
        assert!(t[HISTOGRAM_BINS + 1] > 0.7 && d[HISTOGRAM_BINS + 1] < 0.02);
        assert!(t[HISTOGRAM_BINS + 2] > 0.1 && d[HISTOGRAM_BINS + 2] < 0.01);
        assert!(t[HISTOGRAM_BINS + 3] > 0.4 && b[HISTOGRAM_BINS + 3] == 0.0);
        let sky = ImageStatistics::describe(&frame(|_, y| if y < 16 { 250 } else { 5 }));
        assert!(sky[HISTOGRAM_BINS + 4] > 0.95 && sky[HISTOGRAM_BINS + 5] < 0.05);
    }

    #[test]
    fn extremes_stay_in_range_and_the_result_is_deterministic() {
        let checker = frame(|x, y| if (x + y) % 2 == 0 { 0 } else { 255 });
        let v = ImageStatistics::describe(&checker);
        assert!(v.iter().all(|x| (0.0..=1.0).contains(x)), "{v:?}");
        assert!((v[HISTOGRAM_BINS + 1] - 1.0).abs() < 1e-3);
        assert_eq!(v, ImageStatistics::describe(&checker));
        let one = GreyImage::new(1, 1, vec![128]);
        let v = ImageStatistics::describe(&one);
        assert!(v.iter().all(|x| (0.0..=1.0).contains(x)), "{v:?}");
        assert_eq!(ImageStatistics::dimension_labels().len(), ImageStatistics::DIMS);
    }
}
