//! Where a traversal's descriptors come from (`--descriptor SOURCE`, `--query-descriptor
//! SOURCE`): an ONNX image model run on its colour frames, the `semseq.Descriptor` channel of
//! another recording, or a `.npy` array in frame order. Every source gives one checked vector
//! per kept frame ([`crate::descriptor::check_vectors`]).

use std::path::{Path, PathBuf};

use crate::descriptor::{check_vectors, Descriptors, Distance};
use crate::error::{Error, Result};
use crate::input::{ImageMessages, RawMessage, Traversal};
use crate::model::ImageModel;

/// A descriptor source, as `--descriptor` names it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DescriptorSource {
    /// `model:MODEL.onnx`: the model's output vector of each frame (the preprocessing and
    /// manifest of [`crate::model`]; its `transform` and `labels` do not apply).
    Model(PathBuf),
    /// `DESC.mcap`: a recording with a `semseq.Descriptor` channel, paired by log time, else
    /// header time.
    File(PathBuf),
    /// `FILE.npy`: N x D float32 or float64, one row per message of the image channel, in
    /// log-time order (before `--every`).
    Npy(PathBuf),
}

impl std::str::FromStr for DescriptorSource {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let lower = s.to_ascii_lowercase();
        match s.strip_prefix("model:") {
            Some("") => Err("model: needs the path of an .onnx file, e.g. model:cosplace.onnx".into()),
            Some(p) => Ok(DescriptorSource::Model(PathBuf::from(p))),
            None if lower.ends_with(".npy") => Ok(DescriptorSource::Npy(PathBuf::from(s))),
            None if lower.ends_with(".mcap") => Ok(DescriptorSource::File(PathBuf::from(s))),
            None => Err(format!(
                "{s:?}: expected model:MODEL.onnx, a descriptor recording DESC.mcap or an N x D array FILE.npy"
            )),
        }
    }
}

impl DescriptorSource {
    /// The name in the run metadata: `model:NAME`, `file:NAME` or `npy:NAME`.
    pub fn name(&self) -> String {
        let (kind, p) = match self {
            DescriptorSource::Model(p) => ("model", p),
            DescriptorSource::File(p) => ("file", p),
            DescriptorSource::Npy(p) => ("npy", p),
        };
        format!("{kind}:{}", crate::display::file_name(p))
    }

    /// The file it reads.
    pub fn path(&self) -> &Path {
        match self {
            DescriptorSource::Model(p) | DescriptorSource::File(p) | DescriptorSource::Npy(p) => p,
        }
    }

    /// The descriptors of every kept frame of `traversal`; `model` is the loaded model of a
    /// [`DescriptorSource::Model`] (loaded once for both sides by the caller).
    pub fn compute(
        &self,
        traversal: &Traversal,
        model: Option<&ImageModel>,
        distance: Distance,
    ) -> Result<Descriptors> {
        let d = match self {
            DescriptorSource::Model(_) => {
                let model = model.expect("the caller loads the model");
                let values = model_descriptors(model, traversal, distance)?;
                Descriptors {
                    dims: values.first().map_or(0, Vec::len),
                    values: values.concat(),
                    source: self.name(),
                    model: Some((model.file_name(), model.sha256.clone())),
                }
            }
            DescriptorSource::File(p) => {
                let f = crate::input::descriptors::read_descriptor_file(
                    p,
                    &traversal.path,
                    &traversal.log_times,
                    &traversal.header_times,
                )?;
                Descriptors { dims: f.dims, values: f.values, source: self.name(), model: f.model }
            }
            DescriptorSource::Npy(p) => npy_descriptors(p, traversal, self.name())?,
        };
        if !matches!(self, DescriptorSource::Model(_)) {
            check_vectors(&d.values, d.dims, distance).map_err(|(k, reason)| Error::Descriptors {
                path: self.path().to_path_buf(),
                reason: format!("the descriptor of frame {k} (log time {} ns): {reason}", traversal.log_times[k]),
            })?;
        }
        Ok(d)
    }
}

/// The rows of a `.npy` for the kept frames: the array has one row per message of the image
/// channel (frame k is row `recorded_index[k] * every`).
fn npy_descriptors(path: &Path, traversal: &Traversal, source: String) -> Result<Descriptors> {
    let a = crate::input::descriptors::read_npy(path)?;
    if a.rows != traversal.channel_frames {
        return Err(Error::Descriptors {
            path: path.to_path_buf(),
            reason: format!(
                "{} descriptors, and {} has {} frames on {}: one row per frame of the image channel, in log-time order",
                a.rows,
                crate::display::display_path(&traversal.path),
                traversal.channel_frames,
                traversal.image_topic
            ),
        });
    }
    let mut values = Vec::with_capacity(traversal.recorded_index.len() * a.cols);
    for &i in &traversal.recorded_index {
        let row = i * traversal.every;
        values.extend_from_slice(&a.values[row * a.cols..(row + 1) * a.cols]);
    }
    Ok(Descriptors { dims: a.cols, values, source, model: None })
}

/// `model` run on the traversal's kept frames, in colour: one checked vector per frame.
fn model_descriptors(model: &ImageModel, traversal: &Traversal, distance: Distance) -> Result<Vec<Vec<f32>>> {
    let (images, wanted) = crate::input::traversal::reread_frames(traversal)?;
    let path = &traversal.path;
    let outputs =
        crate::attributes::model_outputs(model, path, &images, &wanted, traversal.max_frame_pixels, "descriptors")?;
    let raw = crate::attributes::every_frame(outputs, &wanted, &images, path)?;
    let frames: Vec<&RawMessage> = wanted.iter().map(|&i| &images.messages[i]).collect();
    check_model_outputs(model, &raw, distance).map_err(crate::attributes::bad_model_output(model, path, &frames))?;
    Ok(raw)
}

/// `model` run on the messages `wanted` of `images` (every message of the channel, from the
/// recording `path`), in colour: `(index, vector)` per frame that gives a picture (all of them
/// but the frames of a video before its first keyframe), checked by [`check_model_outputs`] (of
/// one length, finite, and not all zero for the cosine). Errors name the frame and its log time.
pub fn describe_frames(
    model: &ImageModel,
    path: &Path,
    images: &ImageMessages,
    wanted: &[usize],
    max_frame_pixels: u64,
    distance: Distance,
) -> Result<Vec<(usize, Vec<f32>)>> {
    let outputs = crate::attributes::model_outputs(model, path, images, wanted, max_frame_pixels, "descriptors")?;
    let (index, raw): (Vec<usize>, Vec<Vec<f32>>) = outputs.into_iter().unzip();
    let frames: Vec<&RawMessage> = index.iter().map(|&i| &images.messages[i]).collect();
    check_model_outputs(model, &raw, distance).map_err(crate::attributes::bad_model_output(model, path, &frames))?;
    Ok(index.into_iter().zip(raw).collect())
}

/// The checks of a model's descriptors: one length for all, then [`check_vectors`].
pub fn check_model_outputs(
    model: &ImageModel,
    raw: &[Vec<f32>],
    distance: Distance,
) -> std::result::Result<(), (usize, String)> {
    let dims = crate::model::output_dims(raw, model.dims);
    if let Some((k, e)) =
        raw.iter().enumerate().find_map(|(k, r)| crate::model::check_length(r, dims).err().map(|e| (k, e)))
    {
        return Err((k, e));
    }
    for (k, r) in raw.iter().enumerate() {
        check_vectors(r, dims, distance).map_err(|(_, reason)| (k, reason))?;
    }
    Ok(())
}
