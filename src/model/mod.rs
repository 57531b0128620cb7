//! Stage 1 of the paper (Section III-A, place categorisation): an image model that gives every
//! frame a vector of scene-attribute responses, run in pure Rust with `tract-onnx`.
//!
//! The paper takes the 102 SUN-attribute responses of a places365 CNN and normalises them to
//! [0, 1] before the HMM. semseq runs any ONNX image model with one float32 input
//! `[N, 3, H, W]` (NCHW) and one output of D values per frame:
//!
//! 1. decode the colour frame ([`crate::input::image::decode_colour`]);
//! 2. resize it to the model's fixed H x W exactly as torchvision's `Resize((H, W))` does on a PIL
//!    image (Pillow's antialiased bilinear, [`resize::resize_rgb_bilinear`]), no resize when the
//!    frame has that size already;
//! 3. `ToTensor` and `Normalize`: `(v / 255 - mean[c]) / std[c]` in float32, ImageNet's mean and
//!    std unless the manifest says otherwise (places365's `run_placesCNN_unified.py`);
//! 4. run the network on batches of fixed size ([`TRACT_BATCH`] frames on tract, [`BATCH`] on
//!    ONNX Runtime), batches in parallel (rayon), each batch on one thread, so the numbers do not
//!    depend on the thread count;
//! 5. map the D outputs to [0, 1] with the manifest's [`Transform`].
//!
//! An optional manifest `MODEL.json` beside `MODEL.onnx` ([`Manifest`], `docs/models.md`) gives
//! the mean, std, input and output names, the input size for models whose H x W are dynamic,
//! the attribute names and the transform.

pub mod resize;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rayon::prelude::*;
use serde::Deserialize;
use sha2::{Digest, Sha256};
use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid;

use crate::error::{Error, Result};
use crate::msg;
use crate::setting::Setting;

/// Frames per network run on ONNX Runtime. Fixed, so that a frame's numbers never depend on how
/// many threads share the work (the last batch is padded with zero frames whose outputs are
/// dropped).
pub const BATCH: usize = 8;
/// Frames per network run on tract: one. In a one-off trial on the ResNet-18-shaped bench net
/// (one thread, not a committed benchmark) batches of 8 and 16 were slower than 1; frames run
/// in parallel instead.
pub const TRACT_BATCH: usize = 1;

/// ImageNet's channel means (R, G, B; torchvision's `Normalize` in the places365 demo), the
/// default of [`Manifest::mean`].
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet's channel standard deviations (R, G, B), the default of [`Manifest::std`].
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Which engine runs the network (the setting `model_backend`).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum Backend {
    /// `tract-onnx`, pure Rust, built in (the default: nothing to install).
    #[default]
    Tract,
    /// ONNX Runtime, loaded at run time from this shared library (e.g. the
    /// `onnxruntime/capi/libonnxruntime.so.*` that `pip install onnxruntime` ships); `None`: the
    /// `ORT_DYLIB_PATH` environment variable.
    Onnxruntime(Option<PathBuf>),
}

impl Backend {
    /// The engine's name in the attribute recording's metadata: `tract` or `onnxruntime`.
    pub fn name(&self) -> &'static str {
        match self {
            Backend::Tract => "tract",
            Backend::Onnxruntime(_) => "onnxruntime",
        }
    }
}

/// The ONNX Runtime environment, loaded once per process.
static ORT_ENV: std::sync::OnceLock<std::result::Result<ort::environment::Environment, String>> =
    std::sync::OnceLock::new();

/// The process's ONNX Runtime environment, loaded from `lib` (else `ORT_DYLIB_PATH`) on the
/// first call; a failure to load is kept and returned to every later call.
fn ort_environment(lib: Option<&Path>) -> std::result::Result<&'static ort::environment::Environment, String> {
    let env = ORT_ENV.get_or_init(|| {
        let lib = match lib {
            Some(p) => p.to_path_buf(),
            None => std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from).ok_or_else(|| {
                msg![
                    Setting::ModelBackend,
                    " onnxruntime needs the ONNX Runtime library: give ",
                    Setting::OnnxruntimeLib,
                    " or set ORT_DYLIB_PATH (pip install onnxruntime ships it: python3 -c \"import onnxruntime, os; \
                     print(os.path.dirname(onnxruntime.__file__))\" then capi/libonnxruntime.so.*)"
                ]
                .worded()
            })?,
        };
        let builder = ort::init_from(&lib)
            .map_err(|e| format!("cannot load the ONNX Runtime library {}: {e}", crate::display::display_path(&lib)))?;
        builder
            .build()
            .map_err(|e| format!("cannot start ONNX Runtime from {}: {e}", crate::display::display_path(&lib)))
    });
    env.as_ref().map_err(Clone::clone)
}

/// The engine an [`ImageModel`] runs on.
enum Engine {
    Tract(Plan),
    /// ONNX Runtime sessions, one intra-op thread each, shared by the rayon workers.
    Onnxruntime {
        sessions: std::sync::Mutex<Vec<ort::session::Session>>,
        bytes: Vec<u8>,
        /// The input and output names as ONNX Runtime knows them.
        input: String,
        output: String,
    },
}

/// A new ONNX Runtime session of the model `bytes`, one intra-op and one inter-op thread.
fn ort_session(bytes: &[u8], lib: Option<&Path>) -> std::result::Result<ort::session::Session, String> {
    let env = ort_environment(lib)?;
    let e = |e: &dyn std::fmt::Display| format!("cannot set up an ONNX Runtime session: {e}");
    ort::session::Session::builder(env)
        .map_err(|x| e(&x))?
        .with_intra_threads(1)
        .map_err(|x| e(&x))?
        .with_inter_threads(1)
        .map_err(|x| e(&x))?
        .commit_from_memory(bytes)
        .map_err(|e| format!("ONNX Runtime cannot load the model: {e}"))
}

/// How the D raw outputs of a frame become values in [0, 1] (`transform` in the manifest, the
/// setting `attribute_transform`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Transform {
    /// The values are used as they are and must lie in [0, 1].
    #[default]
    None,
    /// `1 / (1 + exp(-x))` per value.
    Sigmoid,
    /// `exp(x - max) / sum exp(x - max)` over the frame's D values.
    Softmax,
    /// `(x - min) / (max - min)` over the frame's D values (the paper normalises the attribute
    /// responses to [0, 1]); a frame whose values are all equal gives 0.5 everywhere.
    Minmax,
}

impl Transform {
    /// The transform's name, as the manifest and the metadata spell it.
    pub fn name(self) -> &'static str {
        match self {
            Transform::None => "none",
            Transform::Sigmoid => "sigmoid",
            Transform::Softmax => "softmax",
            Transform::Minmax => "minmax",
        }
    }

    /// Apply to one frame's values (in f64, the precision of the HMM).
    pub fn apply(self, x: &[f64]) -> Vec<f64> {
        match self {
            Transform::None => x.to_vec(),
            Transform::Sigmoid => x.iter().map(|&v| 1.0 / (1.0 + (-v).exp())).collect(),
            Transform::Softmax => {
                let m = x.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let e: Vec<f64> = x.iter().map(|&v| (v - m).exp()).collect();
                let s: f64 = e.iter().sum();
                e.into_iter().map(|v| v / s).collect()
            }
            Transform::Minmax => {
                let lo = x.iter().cloned().fold(f64::INFINITY, f64::min);
                let hi = x.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                if hi > lo {
                    x.iter().map(|&v| (v - lo) / (hi - lo)).collect()
                } else {
                    vec![0.5; x.len()]
                }
            }
        }
    }
}

impl std::str::FromStr for Transform {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "none" => Ok(Transform::None),
            "sigmoid" => Ok(Transform::Sigmoid),
            "softmax" => Ok(Transform::Softmax),
            "minmax" => Ok(Transform::Minmax),
            _ => Err(format!("{s:?}: expected none, sigmoid, softmax or minmax")),
        }
    }
}

/// `MODEL.json` beside `MODEL.onnx`: every key optional, unknown keys are an error.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Per-channel mean of `Normalize` (R, G, B), default ImageNet's.
    pub mean: Option<[f32; 3]>,
    /// Per-channel std of `Normalize`, default ImageNet's.
    pub std: Option<[f32; 3]>,
    /// Name of the image input (default: the model's only input).
    pub input: Option<String>,
    /// Name of the attribute output (default: the model's only output).
    pub output: Option<String>,
    /// `[H, W]` of the input, needed when the model leaves them dynamic.
    pub input_size: Option<[usize; 2]>,
    /// The D attribute names.
    pub labels: Option<Vec<String>>,
    /// How the outputs become values in [0, 1] (default `none`).
    pub transform: Option<Transform>,
}

impl Manifest {
    /// `MODEL.json` next to `model`, if there is one.
    pub fn beside(model: &Path) -> Result<Option<Manifest>> {
        let path = model.with_extension("json");
        if !path.is_file() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).map_err(|source| Error::Io { path: path.clone(), source })?;
        Manifest::parse(&text).map(Some).map_err(|reason| Error::ModelManifest { path, reason })
    }

    /// Parse the JSON text of a manifest.
    pub fn parse(text: &str) -> std::result::Result<Manifest, String> {
        let m: Manifest = serde_json::from_str(text).map_err(|e| {
            format!("{e} (keys: mean, std, input, output, input_size, labels, transform; see docs/models.md)")
        })?;
        if let Some(s) = m.std {
            if s.iter().any(|&v| !(v.is_finite() && v > 0.0)) {
                return Err(format!("std {s:?} must be positive"));
            }
        }
        if let Some(s) = m.mean {
            if s.iter().any(|v| !v.is_finite()) {
                return Err(format!("mean {s:?} must be finite"));
            }
        }
        if let Some([h, w]) = m.input_size {
            if h == 0 || w == 0 {
                return Err(format!("input_size [{h}, {w}] must be positive"));
            }
        }
        Ok(m)
    }
}

type Plan = Arc<TypedRunnableModel>;

/// An ONNX image model (a scene-attribute model, or a descriptor model for `--descriptor
/// model:M.onnx`), loaded and prepared for batches of a fixed size.
pub struct ImageModel {
    /// The file as the user named it.
    pub path: PathBuf,
    /// sha256 of the ONNX file, hex.
    pub sha256: String,
    /// Model input (height, width).
    pub input_size: (usize, usize),
    /// Per-channel mean of `Normalize` (R, G, B): the manifest's, else [`IMAGENET_MEAN`].
    pub mean: [f32; 3],
    /// Per-channel std of `Normalize`: the manifest's, else [`IMAGENET_STD`].
    pub std: [f32; 3],
    /// D, the values per frame; 0 when it is not known at load (on ONNX Runtime, or when the
    /// output shape is not fixed by the input shape): D is then the first frame's count, and
    /// every frame must give as many.
    pub dims: usize,
    /// The D attribute names of the manifest, if it gives them.
    pub labels: Option<Vec<String>>,
    /// How the raw outputs become [0, 1]: the caller's, else the manifest's, else `none`.
    pub transform: Transform,
    /// Frames per run: [`TRACT_BATCH`] or [`BATCH`] (or the model's fixed N on ONNX Runtime).
    pub batch: usize,
    /// The name of the image input used.
    pub input_name: String,
    /// The name of the attribute output used.
    pub output_name: String,
    /// The engine's name (`tract` or `onnxruntime`).
    pub backend: &'static str,
    engine: Engine,
}

impl std::fmt::Debug for ImageModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ImageModel")
            .field("path", &self.path)
            .field("input_size", &self.input_size)
            .field("dims", &self.dims)
            .field("transform", &self.transform)
            .finish()
    }
}

/// An [`Error::Model`] about the model file `path`.
fn model_error(path: &Path, reason: impl Into<String>) -> Error {
    Error::Model { path: path.to_path_buf(), reason: reason.into() }
}

/// The manifest `MODEL.json` beside `path`, for messages that tell the user to edit it.
fn manifest_path(path: &Path) -> String {
    crate::display::display_path(&path.with_extension("json"))
}

/// The ONNX file's bytes as a tract model whose interface (inputs, outputs, shapes) can be read.
fn read_onnx(path: &Path, bytes: &[u8]) -> Result<InferenceModel> {
    let mut reader = bytes;
    tract_onnx::onnx().model_for_read(&mut reader).map_err(|e| {
        model_error(
            path,
            format!(
                "not an ONNX model semseq can read ({}); give an .onnx file exported with opset 11 or later",
                tract_reason(&e)
            ),
        )
    })
}

/// The name of a model's node: the input or output name the manifest uses.
fn node_name(m: &InferenceModel, o: OutletId) -> String {
    m.node(o.node).name.clone()
}

/// Picks the image input (the manifest's `input`, else the model's only one), makes it the
/// model's only input, and returns its name.
fn select_input(path: &Path, model: &mut InferenceModel, manifest: &Manifest) -> Result<String> {
    let bad = |reason: String| model_error(path, reason);
    let inputs = model.input_outlets().map_err(|e| bad(tract_reason(&e)))?.to_vec();
    let names = |model: &InferenceModel| inputs.iter().map(|&o| node_name(model, o)).collect::<Vec<_>>();
    let input_ix = match &manifest.input {
        Some(name) => inputs.iter().position(|&o| &node_name(model, o) == name).ok_or_else(|| {
            bad(format!("the manifest names input {name:?}, the model's inputs are {:?}", names(model)))
        })?,
        None if inputs.len() == 1 => 0,
        None => {
            return Err(bad(format!(
                "the model has {} inputs ({:?}); name the image input with \"input\" in the manifest {}",
                inputs.len(),
                names(model),
                manifest_path(path)
            )))
        }
    };
    let input_name = node_name(model, inputs[input_ix]);
    if inputs.len() > 1 {
        model.set_input_outlets(&[inputs[input_ix]]).map_err(|e| bad(tract_reason(&e)))?;
    }
    Ok(input_name)
}

/// Picks the attribute output (the manifest's `output`, else the model's only one) and returns
/// its name.
fn select_output(path: &Path, model: &mut InferenceModel, manifest: &Manifest) -> Result<String> {
    let bad = |reason: String| model_error(path, reason);
    if let Some(name) = &manifest.output {
        model.select_outputs_by_name([name]).map_err(|e| {
            bad(format!("the manifest names output {name:?}, which the model does not have ({})", tract_reason(&e)))
        })?;
    }
    let outputs = model.output_outlets().map_err(|e| bad(tract_reason(&e)))?.to_vec();
    if outputs.len() != 1 {
        return Err(bad(format!(
            "the model has {} outputs ({:?}); name the attribute output with \"output\" in the manifest {}",
            outputs.len(),
            outputs.iter().map(|&o| node_name(model, o)).collect::<Vec<_>>(),
            manifest_path(path)
        )));
    }
    Ok(node_name(model, outputs[0]))
}

/// The shape of the image input `[N, 3, H, W]` as semseq uses it.
struct InputShape {
    /// N when the model fixes it (ONNX Runtime then runs batches of N).
    batch: Option<i64>,
    /// (H, W): fixed by the model, or the manifest's `input_size`.
    size: (usize, usize),
}

/// The input's shape, checked: rank 4, 3 channels, an H x W the model fixes or the manifest
/// gives (and both agree when both do).
fn input_shape(path: &Path, model: &InferenceModel, input_name: &str, manifest: &Manifest) -> Result<InputShape> {
    let bad = |reason: String| model_error(path, reason);
    let fact = model.input_fact(0).map_err(|e| bad(tract_reason(&e)))?.clone();
    let dims: Vec<Option<i64>> = fact.shape.dims().map(|d| d.concretize().and_then(|d| d.to_i64().ok())).collect();
    if !fact.shape.is_open() && dims.len() != 4 {
        return Err(bad(format!("input {input_name:?} has rank {}, expected [N, 3, H, W]", dims.len())));
    }
    if let Some(Some(c)) = dims.get(1) {
        if *c != 3 {
            return Err(bad(format!("input {input_name:?} has {c} channels, expected 3 (RGB, NCHW)")));
        }
    }
    let fixed = match (dims.get(2).copied().flatten(), dims.get(3).copied().flatten()) {
        (Some(h), Some(w)) if h > 0 && w > 0 => Some((h as usize, w as usize)),
        _ => None,
    };
    let size = match (fixed, manifest.input_size) {
        (Some(f), Some([h, w])) if f != (h, w) => {
            return Err(bad(format!(
                "the manifest's input_size [{h}, {w}] differs from the model's fixed input {} x {}",
                f.0, f.1
            )))
        }
        (Some(f), _) => f,
        (None, Some([h, w])) => (h, w),
        (None, None) => {
            return Err(bad(format!(
                "input {input_name:?} has a dynamic height and width; give \"input_size\": [H, W] in the manifest {}",
                manifest_path(path)
            )))
        }
    };
    Ok(InputShape { batch: dims.first().copied().flatten(), size })
}

/// The model optimised for batches of `batch` frames of `(h, w)`, with its output shape when
/// the input shape fixes it (empty otherwise).
fn tract_plan(
    path: &Path,
    model: &InferenceModel,
    batch: usize,
    (h, w): (usize, usize),
) -> Result<(Plan, TVec<usize>)> {
    let bad = |reason: String| model_error(path, reason);
    let m = model
        .clone()
        .with_input_fact(0, f32::fact([batch, 3, h, w]).into())
        .and_then(|m| m.into_optimized())
        .map_err(|e| bad(format!("cannot prepare the model for {batch} x 3 x {h} x {w}: {}", tract_reason(&e))))?;
    let shape = m.output_fact(0).ok().and_then(|f| f.shape.as_concrete().map(|s| s.into()));
    let plan = m.into_runnable().map_err(|e| bad(tract_reason(&e)))?;
    Ok((plan, shape.unwrap_or_default()))
}

/// The tract engine: its plan, the frames per run and D (0 when the output shape is not fixed
/// by the input shape: D is then read per frame, one frame per run).
fn tract_engine(path: &Path, model: &InferenceModel, size: (usize, usize)) -> Result<(Engine, usize, usize)> {
    let (plan, shape) = tract_plan(path, model, TRACT_BATCH, size)?;
    Ok(if shape.first() == Some(&TRACT_BATCH) {
        (Engine::Tract(plan), TRACT_BATCH, shape.iter().skip(1).product())
    } else if TRACT_BATCH == 1 {
        // The output shape is not fixed by the input shape: this plan already runs one frame
        // at a time; D is read per frame.
        (Engine::Tract(plan), 1, 0)
    } else {
        (Engine::Tract(tract_plan(path, model, 1, size)?.0), 1, 0)
    })
}

/// The ONNX Runtime engine: one session per rayon thread, the frames per run (the model's fixed
/// N, else [`BATCH`]) and D = 0 (read per frame).
fn ort_engine(
    path: &Path,
    bytes: Vec<u8>,
    lib: Option<&Path>,
    fixed_batch: Option<i64>,
    manifest: &Manifest,
) -> Result<(Engine, usize, usize)> {
    let n = rayon::current_num_threads().max(1);
    let sessions =
        (0..n).map(|_| ort_session(&bytes, lib).map_err(|r| model_error(path, r))).collect::<Result<Vec<_>>>()?;
    let batch = match fixed_batch {
        Some(n) if n > 0 => n as usize,
        _ => BATCH,
    };
    let ports = |list: &[ort::value::Outlet]| list.iter().map(|o| o.name().to_string()).collect::<Vec<_>>();
    let input = ort_name(path, ports(sessions[0].inputs()), &manifest.input, "input")?;
    let output = ort_name(path, ports(sessions[0].outputs()), &manifest.output, "output")?;
    Ok((Engine::Onnxruntime { sessions: std::sync::Mutex::new(sessions), bytes, input, output }, batch, 0))
}

/// The input or output (`what`) ONNX Runtime uses: the manifest's `wanted`, else the only one.
fn ort_name(path: &Path, names: Vec<String>, wanted: &Option<String>, what: &str) -> Result<String> {
    match wanted {
        Some(w) if names.contains(w) => Ok(w.clone()),
        Some(w) => Err(model_error(path, format!("ONNX Runtime finds no {what} {w:?} (it has {names:?})"))),
        None if names.len() == 1 => Ok(names[0].clone()),
        None => Err(model_error(
            path,
            format!("the model has {} {what}s ({names:?}); name one with \"{what}\" in the manifest", names.len()),
        )),
    }
}

/// The manifest's labels, one per output value when D is known.
fn check_labels(path: &Path, labels: Option<&[String]>, dims: usize) -> Result<()> {
    match labels {
        Some(l) if dims != 0 && l.len() != dims => Err(Error::ModelManifest {
            path: path.with_extension("json"),
            reason: format!("{} labels for a model with {} outputs per frame", l.len(), dims),
        }),
        _ => Ok(()),
    }
}

/// A tract error with its causes, on one line.
fn tract_reason(e: &TractError) -> String {
    format!("{e:#}").replace('\n', " ")
}

impl ImageModel {
    /// Load `path` (and `MODEL.json` beside it, if present) for tract; `transform` overrides
    /// the manifest's.
    pub fn load(path: &Path, transform: Option<Transform>) -> Result<ImageModel> {
        Self::load_with(path, transform, &Backend::Tract)
    }

    /// [`load`](Self::load) on a chosen engine. tract reads the model's interface (inputs,
    /// outputs, H x W) either way.
    pub fn load_with(path: &Path, transform: Option<Transform>, backend: &Backend) -> Result<ImageModel> {
        crate::files::check_regular_file(path)?;
        let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
        let sha256 = Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect::<String>();
        let manifest = Manifest::beside(path)?.unwrap_or_default();
        let mut model = read_onnx(path, &bytes)?;
        let input_name = select_input(path, &mut model, &manifest)?;
        let output_name = select_output(path, &mut model, &manifest)?;
        let shape = input_shape(path, &model, &input_name, &manifest)?;
        let (engine, batch, dims) = match backend {
            Backend::Tract => tract_engine(path, &model, shape.size)?,
            Backend::Onnxruntime(lib) => ort_engine(path, bytes, lib.as_deref(), shape.batch, &manifest)?,
        };
        check_labels(path, manifest.labels.as_deref(), dims)?;
        Ok(ImageModel {
            path: path.to_path_buf(),
            sha256,
            input_size: shape.size,
            mean: manifest.mean.unwrap_or(IMAGENET_MEAN),
            std: manifest.std.unwrap_or(IMAGENET_STD),
            dims,
            labels: manifest.labels.clone(),
            transform: transform.or(manifest.transform).unwrap_or_default(),
            batch,
            input_name,
            output_name,
            backend: backend.name(),
            engine,
        })
    }

    /// The channel metadata recording which model made the attributes (or descriptors) and how;
    /// `transform`: whether the preprocessing names the model's transform (attributes only).
    pub fn metadata(
        &self,
        recording: &Path,
        image_topic: &str,
        transform: bool,
    ) -> std::collections::BTreeMap<String, String> {
        let mut m = std::collections::BTreeMap::new();
        m.insert("model".to_string(), self.file_name());
        m.insert("model_sha256".to_string(), self.sha256.clone());
        let (h, w) = self.input_size;
        let mut pre = serde_json::json!({
            "decode": "RGB, 8 bits",
            "resize": "bilinear, antialiased (Pillow Image.resize BILINEAR, as torchvision Resize((H, W)) on PIL images); none at the input size",
            "input_size": [h, w],
            "scale": "1/255",
            "mean": self.mean,
            "std": self.std,
            "layout": "NCHW float32",
            "transform": self.transform.name(),
        });
        if !transform {
            pre.as_object_mut().expect("an object").remove("transform");
        }
        m.insert("preprocessing".to_string(), pre.to_string());
        m.insert("source_recording".to_string(), crate::display::file_name(recording));
        m.insert("image_topic".to_string(), image_topic.to_string());
        m.insert("backend".to_string(), self.backend.to_string());
        m.insert("semseq_version".to_string(), env!("CARGO_PKG_VERSION").to_string());
        m
    }

    /// The file name, for metadata and the Rerun view.
    pub fn file_name(&self) -> String {
        crate::display::file_name(&self.path)
    }

    /// A frame (interleaved RGB, `w x h`) as the model's input: resized to its H x W like
    /// torchvision's `Resize`, then `(v / 255 - mean) / std` per channel, CHW float32.
    pub fn input_tensor(&self, rgb: &[u8], w: usize, h: usize) -> Vec<f32> {
        let (mh, mw) = self.input_size;
        let resized;
        let px = if (w, h) == (mw, mh) {
            rgb
        } else {
            resized = resize::resize_rgb_bilinear(rgb, w, h, mw, mh);
            &resized
        };
        let plane = mw * mh;
        let mut out = vec![0f32; 3 * plane];
        for (i, p) in px.chunks_exact(3).enumerate() {
            for c in 0..3 {
                out[c * plane + i] = (p[c] as f32 / 255.0 - self.mean[c]) / self.std[c];
            }
        }
        out
    }

    /// Run the network on up to [`Self::batch`] input tensors (each `3 * H * W`), one thread:
    /// the raw outputs of each frame.
    pub fn run_batch(&self, inputs: &[Vec<f32>]) -> Result<Vec<Vec<f32>>> {
        let bad = |reason: String| model_error(&self.path, reason);
        let (h, w) = self.input_size;
        let plane = 3 * h * w;
        let mut data = vec![0f32; self.batch * plane];
        assert!(inputs.len() <= self.batch && !inputs.is_empty());
        for (k, t) in inputs.iter().enumerate() {
            data[k * plane..(k + 1) * plane].copy_from_slice(t);
        }
        let (shape, values): (Vec<usize>, Vec<f32>) = match &self.engine {
            Engine::Tract(plan) => {
                let tensor = Tensor::from_shape(&[self.batch, 3, h, w], &data).map_err(|e| bad(tract_reason(&e)))?;
                let out = plan
                    .run(tvec!(tensor.into()))
                    .map_err(|e| bad(format!("inference failed: {}", tract_reason(&e))))?;
                let view = out[0]
                    .to_plain_array_view::<f32>()
                    .map_err(|e| bad(format!("output {:?} is not float32 ({})", self.output_name, tract_reason(&e))))?;
                (view.shape().to_vec(), view.iter().cloned().collect())
            }
            Engine::Onnxruntime { sessions, bytes, input, output } => {
                let taken = sessions.lock().expect("session pool").pop();
                let mut session = match taken {
                    Some(s) => s,
                    None => ort_session(bytes, None).map_err(|r| model_error(&self.path, r))?,
                };
                let result = (|| -> std::result::Result<(Vec<usize>, Vec<f32>), String> {
                    let t = ort::value::Tensor::from_array(([self.batch, 3, h, w], data)).map_err(|e| e.to_string())?;
                    let out =
                        session.run(ort::inputs![input.as_str() => t]).map_err(|e| format!("inference failed: {e}"))?;
                    let value = out.get(output.as_str()).ok_or_else(|| format!("no output {output:?}"))?;
                    let (shape, v) = value
                        .try_extract_tensor::<f32>()
                        .map_err(|e| format!("output {:?} is not float32 ({e})", self.output_name))?;
                    Ok((shape.iter().map(|&d| d.max(0) as usize).collect(), v.to_vec()))
                })();
                sessions.lock().expect("session pool").push(session);
                result.map_err(bad)?
            }
        };
        check_vector_output(&shape, self.batch)
            .map_err(|reason| bad(format!("output {:?} {reason}", self.output_name)))?;
        if values.is_empty() || !values.len().is_multiple_of(self.batch) {
            return Err(bad(format!(
                "output {:?} has {} values for a batch of {} frames",
                self.output_name,
                values.len(),
                self.batch
            )));
        }
        let per = values.len() / self.batch;
        Ok(values.chunks_exact(per).take(inputs.len()).map(|c| c.to_vec()).collect())
    }
}

/// The output of a batch of `batch` frames is one vector per frame: `[N, D]`, or `[N, D, 1, 1]`
/// and the like (a pooled feature map), or `[D]` for one frame; not a feature map `[N, C, H, W]`.
pub fn check_vector_output(shape: &[usize], batch: usize) -> std::result::Result<(), String> {
    let vector = match shape {
        [] => false,
        [_] => batch == 1,
        [n, rest @ ..] => *n == batch && rest.iter().filter(|&&d| d != 1).count() <= 1,
    };
    if vector {
        Ok(())
    } else {
        Err(format!(
            "has shape {shape:?} for a batch of {batch}: the model must give one vector per frame ([N, D]); \
             pool or flatten its output in the export"
        ))
    }
}

/// Per-frame model outputs mapped to [0, 1] by `transform`, checked: every vector has `dims`
/// values (the first frame's count when `dims` is 0), finite, in [0, 1] and not all zero. An
/// error carries the index of the vector it is about.
pub fn finish_outputs(
    raw: Vec<Vec<f32>>,
    transform: Transform,
    dims: usize,
) -> std::result::Result<Vec<Vec<f64>>, (usize, String)> {
    let dims = output_dims(&raw, dims);
    raw.into_iter()
        .enumerate()
        .map(|(k, r)| {
            check_length(&r, dims).map_err(|e| (k, e))?;
            let v = transform.apply(&r.iter().map(|&x| f64::from(x)).collect::<Vec<_>>());
            check_probabilities(&v, transform).map_err(|e| (k, e))?;
            Ok(v)
        })
        .collect()
}

/// D of a model's outputs: `dims` as the model fixes it, else (0) the first frame's count.
pub fn output_dims(raw: &[Vec<f32>], dims: usize) -> usize {
    if dims == 0 {
        raw.first().map_or(0, Vec::len)
    } else {
        dims
    }
}

/// A frame's output has the `dims` values of the others ([`output_dims`]).
pub fn check_length(frame: &[f32], dims: usize) -> std::result::Result<(), String> {
    if frame.len() == dims {
        Ok(())
    } else {
        Err(format!("the model gave {} values for this frame and {dims} for the first", frame.len()))
    }
}

/// The checks every attribute vector passes before the HMM: finite, in [0, 1], not all zero.
pub fn check_probabilities(v: &[f64], transform: Transform) -> std::result::Result<(), String> {
    if v.is_empty() {
        return Err("probabilities is empty".into());
    }
    if let Some((k, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
        return Err(format!("probability {k} is {x}, not a finite number"));
    }
    if let Some((k, x)) = v.iter().enumerate().find(|(_, x)| !(0.0..=1.0).contains(*x)) {
        let hint = if transform == Transform::None {
            msg![
                " (raw responses? map them with ",
                Setting::AttributeTransform,
                " sigmoid|softmax|minmax, or \"transform\" in the model's manifest)"
            ]
            .worded()
        } else {
            String::new()
        };
        return Err(format!("probability {k} is {x}, outside [0, 1]{hint}"));
    }
    if v.iter().all(|&x| x == 0.0) {
        return Err(format!("all {} probabilities are zero (a failed attribute inference?)", v.len()));
    }
    Ok(())
}

/// Run `model` over `frames` (index order), `decode(k)` giving frame k's RGB pixels and size;
/// batches run in parallel, each on one thread. `progress` is stepped once per frame.
pub fn infer_frames<F>(
    model: &ImageModel,
    count: usize,
    decode: F,
    progress: &indicatif::ProgressBar,
) -> Result<Vec<Vec<f32>>>
where
    F: Fn(usize) -> Result<(Vec<u8>, usize, usize)> + Sync,
{
    let starts: Vec<usize> = (0..count).step_by(model.batch).collect();
    let batches: Vec<Vec<Vec<f32>>> = starts
        .par_iter()
        .map(|&s| {
            let inputs = (s..(s + model.batch).min(count))
                .map(|k| decode(k).map(|(rgb, w, h)| model.input_tensor(&rgb, w, h)))
                .collect::<Result<Vec<_>>>()?;
            let out = model.run_batch(&inputs)?;
            progress.inc(inputs.len() as u64);
            Ok(out)
        })
        .collect::<Result<_>>()?;
    Ok(batches.into_iter().flatten().collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transforms_map_to_the_unit_interval() {
        let x = [-2.0, 0.0, 3.0];
        let s = Transform::Sigmoid.apply(&x);
        assert!((s[1] - 0.5).abs() < 1e-15 && s[0] < 0.5 && s[2] > 0.95);
        let p = Transform::Softmax.apply(&x);
        assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        assert!(p[2] > p[1] && p[1] > p[0]);
        assert_eq!(Transform::Minmax.apply(&x), vec![0.0, 0.4, 1.0]);
        assert_eq!(Transform::Minmax.apply(&[7.0, 7.0]), vec![0.5, 0.5]);
        assert_eq!(Transform::None.apply(&x), x.to_vec());
        // Softmax does not overflow on large logits.
        let big = Transform::Softmax.apply(&[1000.0, 1000.0]);
        assert_eq!(big, vec![0.5, 0.5]);
    }

    #[test]
    fn the_manifest_is_strict_about_its_keys() {
        let m = Manifest::parse(r#"{"mean": [0.5, 0.5, 0.5], "transform": "minmax", "input_size": [24, 32]}"#).unwrap();
        assert_eq!(m.transform, Some(Transform::Minmax));
        assert_eq!(m.input_size, Some([24, 32]));
        let e = Manifest::parse(r#"{"means": [0.5, 0.5, 0.5]}"#).unwrap_err();
        assert!(e.contains("unknown field `means`") && e.contains("docs/models.md"), "{e}");
        assert!(Manifest::parse(r#"{"transform": "relu"}"#).is_err());
        assert!(Manifest::parse(r#"{"std": [0.0, 1.0, 1.0]}"#).unwrap_err().contains("positive"));
    }

    #[test]
    fn out_of_range_values_name_the_transform_setting() {
        let e = finish_outputs(vec![vec![0.5, 1.5]], Transform::None, 0).unwrap_err();
        assert_eq!(e.0, 0);
        // Worded by the front end's wording; the library's own (no wording installed in these
        // tests) is the field.
        assert!(e.1.contains("attribute_transform sigmoid|softmax|minmax") && !e.1.contains("--"), "{}", e.1);
        let ok = finish_outputs(vec![vec![0.5, 1.5]], Transform::Minmax, 0).unwrap();
        assert_eq!(ok, vec![vec![0.0, 1.0]]);
        let e = finish_outputs(vec![vec![0.5, 0.5], vec![0.5]], Transform::None, 0).unwrap_err();
        assert_eq!(e.0, 1);
        assert!(e.1.contains("1 values for this frame and 2"), "{}", e.1);
    }
}
