//! # parallax-panoptic — the paper's deep-learning stage: a learned panoptic segmenter
//!
//! Owns the [`LearnedSegmenter`] (the shipped float model or its int8 variant, both built
//! into the binary: [`Shipped`]; or any file): a Panoptic-DeepLab-shaped ONNX network (semantic,
//! instance-centre and centre-offset heads) run by ONNX Runtime through `ort`, with the
//! preprocessing and Panoptic-DeepLab's post-processing ([`post`]) written here; panoptic
//! quality ([`pq`]); and obtaining ONNX Runtime itself ([`runtime`]).
//!
//! Model contract (any Panoptic-DeepLab ONNX that keeps it drops in by path): input `image`
//! `[1, 3, H, W]` float RGB in `[0, 1]`; outputs `semantic [1, C, h, w]` logits, one channel
//! per class of the model's class table ([`Classes`]: ours, channel k = class k — the shipped
//! models have 0 none, 1 ground, 2 wall, 3 box, 4 cylinder, 5 sphere —, or COCO panoptic's
//! 133 categories, mapped to ours after the argmax), `center
//! [1, 1, h, w]` heatmap (or `center_logits`, the same before its sigmoid), `offset
//! [1, 2, h, w]` (dy, dx) in input pixels. Heads at a lower resolution than the input
//! (`h × w`, e.g. Panoptic-DeepLab's 1/4) are upsampled bilinearly to `H × W` here
//! ([`post::resize_bilinear`]): the shipped models leave that step to us, which is cheaper
//! than ONNX Runtime's Resize and sigmoid at full resolution (`tools/quarter_heads.py`;
//! `tools/merge_heads.py` computes their three heads as one convolution, bit-identically).
//! The left image is area-averaged to `W × H`; labels are mapped back to full resolution by
//! nearest neighbour.
//!
//! Must not: see ground truth; it only reads the left image.

pub mod post;
pub mod pq;
pub mod runtime;

use ndarray::Array4;
use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;
use ort::value::TensorRef;
use parallax_scene::class::Classes;
use parallax_types::StereoFrame;
use parallax_types::{SegmentError, Segmentation, Segmenter};
use post::{Heads, PostConfig};
use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};

/// The shipped model, relative to the repository root.
pub const DEFAULT_MODEL: &str = "models/panoptic.onnx";

/// The shipped model's bytes, built into the binary: `learned` works from any directory and
/// on a machine that has only the binary. `PARALLAX_MODEL=/path/m.onnx` replaces it.
pub static SHIPPED_MODEL: &[u8] = include_bytes!("../../../models/panoptic.onnx");

/// The int8 variant of the shipped model (`tools/quantize_panoptic.py`; model card:
/// models/README.md), built into the binary beside it.
pub static SHIPPED_INT8_MODEL: &[u8] = include_bytes!("../../../models/panoptic-int8.onnx");

/// Which of the models built into the binary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Shipped {
    /// `models/panoptic.onnx`, float32.
    #[default]
    Float,
    /// `models/panoptic-int8.onnx`: its convolutions int8 except the heads'.
    Int8,
}

/// The environment variable that replaces the shipped model.
pub const MODEL_ENV: &str = "PARALLAX_MODEL";

#[derive(Debug, thiserror::Error)]
pub enum PanopticError {
    #[error(transparent)]
    Runtime(#[from] runtime::RuntimeError),
    #[error("model {path} not found: pass an existing ONNX file, or use --segmenter gt")]
    MissingModel { path: PathBuf },
    #[error("model {path}: {message}")]
    Model { path: PathBuf, message: String },
}

/// The learned segmenter: one ONNX Runtime session, reused across frames.
pub struct LearnedSegmenter {
    session: Session,
    name: String,
    width: usize,
    height: usize,
    input: Array4<f32>,
    post: PostConfig,
    /// The model gives the centre head as `center_logits` (before its sigmoid), not `center`.
    center_logits: bool,
    /// What its semantic channels mean.
    classes: Classes,
    /// Heads upsampled to the input size when the model gives them smaller (reused).
    upsampled: [Vec<f32>; 3],
}

impl LearnedSegmenter {
    /// Loads `path` with `threads` intra-op threads (spinning off, so a busy machine does not
    /// make them fight).
    pub fn from_file(path: &Path, threads: usize, classes: Classes) -> Result<LearnedSegmenter, PanopticError> {
        if !path.is_file() {
            return Err(PanopticError::MissingModel { path: path.to_owned() });
        }
        LearnedSegmenter::load(path, None, threads, classes)
    }

    /// A model built into the binary, or the file `PARALLAX_MODEL` names.
    pub fn shipped(which: Shipped, threads: usize, classes: Classes) -> Result<LearnedSegmenter, PanopticError> {
        match (std::env::var_os(MODEL_ENV), which) {
            (Some(p), _) if !p.is_empty() => LearnedSegmenter::from_file(Path::new(&p), threads, classes),
            (_, Shipped::Float) => {
                LearnedSegmenter::load(Path::new("panoptic.onnx"), Some(SHIPPED_MODEL), threads, classes)
            }
            (_, Shipped::Int8) => {
                LearnedSegmenter::load(Path::new("panoptic-int8.onnx"), Some(SHIPPED_INT8_MODEL), threads, classes)
            }
        }
    }

    /// A session on `bytes` (named `path`), or on the file `path`.
    fn load(
        path: &Path,
        bytes: Option<&[u8]>,
        threads: usize,
        classes: Classes,
    ) -> Result<LearnedSegmenter, PanopticError> {
        let env = runtime::environment()?;
        let model_err = |message: String| PanopticError::Model { path: path.to_owned(), message };
        let session = Session::builder(env)
            .and_then(|b| Ok(b.with_optimization_level(GraphOptimizationLevel::All)?))
            .and_then(|b| Ok(b.with_intra_threads(threads.max(1))?))
            .and_then(|b| Ok(b.with_intra_op_spinning(false)?))
            .and_then(|mut b| match bytes {
                Some(bytes) => b.commit_from_memory(bytes),
                None => b.commit_from_file(path),
            })
            .map_err(|e| model_err(e.to_string()))?;
        let input = session.inputs().first().ok_or_else(|| model_err("has no input".into()))?;
        let dims: Vec<i64> = input.dtype().tensor_shape().map(|s| s.iter().copied().collect()).unwrap_or_default();
        let [1, 3, h, w] = dims[..] else {
            return Err(model_err(format!("input `{}` has shape {dims:?}, expected [1, 3, H, W]", input.name())));
        };
        let has = |name: &str| session.outputs().iter().any(|o| o.name() == name);
        for name in ["semantic", "offset"] {
            if !has(name) {
                return Err(model_err(format!("has no output `{name}` (the contract: semantic, center, offset)")));
            }
        }
        let center_logits = !has("center") && has("center_logits");
        if !has("center") && !center_logits {
            return Err(model_err("has no output `center` (the contract: semantic, center, offset)".into()));
        }
        let (width, height) = (w as usize, h as usize);
        // Shapes the model declares are checked now; dimensions it leaves dynamic, when it runs.
        for (name, channels) in contract(center_logits, classes) {
            let output = session.outputs().iter().find(|o| o.name() == name).expect("checked above");
            if let Some(dims) = output.dtype().tensor_shape() {
                check_head(name, &channels, &dims[..], (width, height)).map_err(model_err)?;
            }
        }
        let name = format!(
            "learned:{}",
            path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned())
        );
        Ok(LearnedSegmenter {
            session,
            name,
            width,
            height,
            input: Array4::zeros((1, 3, height, width)),
            post: PostConfig::default(),
            center_logits,
            classes,
            upsampled: Default::default(),
        })
    }

    /// The network's input size `(width, height)`.
    pub fn input_size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Runs the network on the left image and returns its heads at the input size (planar
    /// copies; the centre head as a heatmap in [0, 1]).
    pub fn infer(&mut self, frame: &StereoFrame) -> Result<HeadOutputs, SegmentError> {
        self.prepare(frame);
        self.with_heads(|h| {
            let sigmoid = |v: &f32| if h.center_logits { 1.0 / (1.0 + (-v).exp()) } else { *v };
            HeadOutputs {
                semantic: h.semantic.to_vec(),
                center: h.center.iter().map(sigmoid).collect(),
                offset: h.offset.to_vec(),
            }
        })
    }

    /// Area-averages the left image into the input tensor.
    fn prepare(&mut self, frame: &StereoFrame) {
        let (fw, fh) = (frame.intrinsics.width as usize, frame.intrinsics.height as usize);
        area_average(&frame.left.rgb, fw, fh, &mut self.input);
    }

    /// Runs the network on the prepared input and hands `then` its heads at the input size:
    /// borrowed from ONNX Runtime's output buffers when the model gives them at that size,
    /// else upsampled into reused buffers.
    fn with_heads<T>(&mut self, then: impl FnOnce(&Heads) -> T) -> Result<T, SegmentError> {
        let LearnedSegmenter { session, input, width, height, center_logits, classes, upsampled, .. } = self;
        let (w, h) = (*width, *height);
        let tensor = TensorRef::from_array_view(&*input).map_err(|e| SegmentError(e.to_string()))?;
        let outputs = session.run(ort::inputs!["image" => tensor]).map_err(|e| SegmentError(e.to_string()))?;
        let [sem, ctr, off] = upsampled;
        let [semantic, center, offset] = contract(*center_logits, *classes);
        let heads = Heads {
            width: w,
            height: h,
            semantic: head(&outputs, semantic, (w, h), sem)?,
            classes: *classes,
            center: head(&outputs, center, (w, h), ctr)?,
            center_logits: *center_logits,
            offset: head(&outputs, offset, (w, h), off)?,
        };
        Ok(then(&heads))
    }
}

/// The three heads the model contract names, with the channel counts they may have: one per
/// class of the model's class table (`classes`), one centre heatmap (or its logits), the
/// offsets' (dy, dx).
fn contract(center_logits: bool, classes: Classes) -> [(&'static str, RangeInclusive<usize>); 3] {
    [
        ("semantic", classes.channels()),
        (if center_logits { "center_logits" } else { "center" }, 1..=1),
        ("offset", 2..=2),
    ]
}

/// Whether a head of shape `dims` fits the contract for an input of `(w, h)`: `[1, channels,
/// h', w']` with the heads no larger than the input. Negative dimensions (dynamic, as a model
/// declares them before it runs) pass.
fn check_head(
    name: &str,
    channels: &RangeInclusive<usize>,
    dims: &[i64],
    (w, h): (usize, usize),
) -> Result<(), String> {
    let fits = |d: i64, want: &RangeInclusive<usize>| d < 0 || want.contains(&(d as usize));
    let within = |d: i64, most: usize| d < 0 || (d > 0 && d as usize <= most);
    let expected = match (channels.start(), channels.end()) {
        (a, b) if a == b => a.to_string(),
        (a, b) => format!("{a} to {b}"),
    };
    match *dims {
        [n, c, sh, sw] if fits(n, &(1..=1)) && fits(c, channels) && within(sh, h) && within(sw, w) => Ok(()),
        _ => Err(format!(
            "output `{name}` has shape {dims:?}, expected [1, {expected}, h, w] with h <= {h} and w <= {w} (the contract: models/README.md)"
        )),
    }
}

/// Output `name` (with `channels` planes) at the input size `(w, h)`: ONNX Runtime's own
/// buffer when it is that size, else upsampled into `buffer`.
fn head<'a>(
    outputs: &'a ort::session::SessionOutputs,
    (name, channels): (&str, RangeInclusive<usize>),
    (w, h): (usize, usize),
    buffer: &'a mut Vec<f32>,
) -> Result<&'a [f32], SegmentError> {
    let (shape, data) = outputs[name].try_extract_tensor::<f32>().map_err(|e| SegmentError(format!("{name}: {e}")))?;
    check_head(name, &channels, &shape[..], (w, h)).map_err(SegmentError)?;
    let (sw, sh) = (shape[3] as usize, shape[2] as usize);
    if (sw, sh) == (w, h) {
        return Ok(data);
    }
    post::resize_bilinear(data, shape[1] as usize, (sw, sh), (w, h), buffer);
    Ok(buffer)
}

/// The network's three heads at its input size, planar (`channel * w * h + y * w + x`).
#[derive(Debug, Clone, PartialEq)]
pub struct HeadOutputs {
    /// One logit per semantic channel (the model's class table).
    pub semantic: Vec<f32>,
    /// The centre heatmap in [0, 1] (logits are passed through the sigmoid).
    pub center: Vec<f32>,
    /// Each pixel's offset to its centre, (dy, dx) in pixels of the input.
    pub offset: Vec<f32>,
}

/// Where one segmentation's time goes (wall-clock seconds).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Profile {
    /// Area-averaging the left image into the input tensor.
    pub pre_s: f64,
    /// ONNX Runtime's run.
    pub inference_s: f64,
    /// Panoptic post-processing and upsampling to the camera's resolution.
    pub post_s: f64,
}

impl LearnedSegmenter {
    /// Segments `frame` as [`Segmenter::segment`] does, timing its three parts.
    pub fn profile(&mut self, frame: &StereoFrame) -> Result<(Segmentation, Profile), SegmentError> {
        let t0 = std::time::Instant::now();
        self.prepare(frame);
        let t1 = std::time::Instant::now();
        let (post, mut t2) = (self.post, t1);
        let small = self.with_heads(|heads| {
            t2 = std::time::Instant::now();
            post::panoptic(heads, &post)
        })?;
        let seg = upsample(&small, frame.intrinsics.width as usize, frame.intrinsics.height as usize);
        let secs = |a: std::time::Instant, b: std::time::Instant| (b - a).as_secs_f64();
        let profile = Profile { pre_s: secs(t0, t1), inference_s: secs(t1, t2), post_s: t2.elapsed().as_secs_f64() };
        Ok((seg, profile))
    }
}

impl Segmenter for LearnedSegmenter {
    fn name(&self) -> &str {
        &self.name
    }

    fn segment(&mut self, frame: &StereoFrame) -> Result<Segmentation, SegmentError> {
        self.prepare(frame);
        let post = self.post;
        let small = self.with_heads(|heads| post::panoptic(heads, &post))?;
        Ok(upsample(&small, frame.intrinsics.width as usize, frame.intrinsics.height as usize))
    }
}

/// Area-averages an RGB8 image of `fw × fh` into the `[1, 3, H, W]` input tensor, each value
/// rounded to 8 bits as the training data was (half to even, like numpy) and scaled to [0, 1].
pub fn area_average(rgb: &[u8], fw: usize, fh: usize, input: &mut Array4<f32>) {
    let (h, w) = (input.shape()[2], input.shape()[3]);
    let span = |i: usize, full: usize, n: usize| (i * full / n, ((i + 1) * full / n).max(i * full / n + 1));
    let planes = input.as_slice_mut().expect("the input tensor is contiguous");
    if fw == 2 * w && fh == 2 * h {
        // The camera's 640 × 480 into 320 × 240: 2 × 2 blocks, no spans to look up.
        let (r, g) = planes.split_at_mut(h * w);
        let (g, b) = g.split_at_mut(h * w);
        let out = r.chunks_exact_mut(w).zip(g.chunks_exact_mut(w)).zip(b.chunks_exact_mut(w));
        for (((r, g), b), rows) in out.zip(rgb.chunks_exact(2 * fw * 3)) {
            let (top, bottom) = rows.split_at(fw * 3);
            for ((((r, g), b), t), d) in
                r.iter_mut().zip(g.iter_mut()).zip(b.iter_mut()).zip(top.chunks_exact(6)).zip(bottom.chunks_exact(6))
            {
                // The mean of four, rounded half to even, in integers: `q + 1` when the
                // remainder is 3, or 2 with `q` odd.
                let mean = |c: usize| {
                    let sum = t[c] as u32 + t[c + 3] as u32 + d[c] as u32 + d[c + 3] as u32;
                    ((sum + 1 + ((sum >> 2) & 1)) >> 2) as f32 / 255.0
                };
                (*r, *g, *b) = (mean(0), mean(1), mean(2));
            }
        }
        return;
    }
    let columns: Vec<(usize, usize)> = (0..w).map(|x| span(x, fw, w)).collect();
    let mut sums = vec![[0u32; 3]; w];
    for y in 0..h {
        let (y0, y1) = span(y, fh, h);
        sums.fill([0; 3]);
        for row in rgb[y0 * fw * 3..y1 * fw * 3].chunks_exact(fw * 3) {
            for (sum, &(x0, x1)) in sums.iter_mut().zip(&columns) {
                for p in row[x0 * 3..x1 * 3].chunks_exact(3) {
                    for c in 0..3 {
                        sum[c] += p[c] as u32;
                    }
                }
            }
        }
        for (x, (sum, &(x0, x1))) in sums.iter().zip(&columns).enumerate() {
            let n = ((y1 - y0) * (x1 - x0)) as f32;
            for c in 0..3 {
                planes[(c * h + y) * w + x] = (sum[c] as f32 / n).round_ties_even() / 255.0;
            }
        }
    }
}

/// Nearest-neighbour resize of a segmentation to `width × height` (areas recounted).
pub fn upsample(s: &Segmentation, width: usize, height: usize) -> Segmentation {
    let (sw, sh) = (s.width as usize, s.height as usize);
    let mut labels = Vec::with_capacity(width * height);
    let top = s.segments.iter().map(|g| g.label as usize).max().unwrap_or(0);
    let mut area = vec![0u32; top + 1];
    if width.is_multiple_of(sw) && height.is_multiple_of(sh) {
        // An integer factor (the camera is twice the network's size): each label becomes a
        // block, and each segment's area grows by the block's.
        let (fx, fy) = (width / sw, height / sh);
        for row in s.labels.chunks_exact(sw) {
            let start = labels.len();
            labels.extend(row.iter().flat_map(|&l| std::iter::repeat_n(l, fx)));
            for _ in 1..fy {
                labels.extend_from_within(start..start + width);
            }
        }
        for &l in &s.labels {
            if let Some(a) = area.get_mut(l as usize) {
                *a += (fx * fy) as u32;
            }
        }
    } else {
        let columns: Vec<usize> = (0..width).map(|x| x * sw / width).collect();
        for y in 0..height {
            let row = &s.labels[y * sh / height * sw..][..sw];
            labels.extend(columns.iter().map(|&x| row[x]));
        }
        for &l in &labels {
            if let Some(a) = area.get_mut(l as usize) {
                *a += 1;
            }
        }
    }
    let segments = s.segments.iter().map(|g| parallax_types::Segment { area: area[g.label as usize], ..*g }).collect();
    Segmentation { width: width as u32, height: height as u32, labels, segments }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_head_fits_the_contract_only_as_one_batch_of_its_channels_no_larger_than_the_input() {
        let input = (320, 240);
        for ok in [[1, 2, 60, 80], [1, 2, 240, 320], [1, 2, 1, 1], [-1, 2, -1, -1], [-1, -1, -1, -1]] {
            assert_eq!(check_head("offset", &(2..=2), &ok, input), Ok(()), "{ok:?}");
        }
        for bad in [
            &[2, 240, 320][..],
            &[1, 2, 60, 80, 1],
            &[2, 2, 60, 80],
            &[1, 1, 60, 80],
            &[1, 3, 60, 80],
            &[1, 2, 241, 320],
            &[1, 2, 240, 321],
            &[1, 2, 0, 80],
            &[0, 2, 60, 80],
            &[1, 0, 60, 80],
        ] {
            let e = check_head("offset", &(2..=2), bad, input).expect_err("breaks the contract");
            assert_eq!(
                e,
                format!(
                    "output `offset` has shape {bad:?}, expected [1, 2, h, w] with h <= 240 and w <= 320 \
                     (the contract: models/README.md)"
                )
            );
        }
    }

    #[test]
    fn the_contract_names_a_channel_per_class_one_centre_plane_and_two_offsets() {
        let parallax = parallax_scene::class::COUNT;
        assert_eq!(
            contract(false, Classes::Parallax),
            [("semantic", 2..=parallax), ("center", 1..=1), ("offset", 2..=2)]
        );
        assert_eq!(
            contract(true, Classes::Coco),
            [("semantic", 133..=133), ("center_logits", 1..=1), ("offset", 2..=2)]
        );
        // A parallax model may know the first classes only (the shipped one: six), a COCO
        // model has all 133.
        let (ok, input) = ([1, 6, 60, 80], (320, 240));
        assert_eq!(check_head("semantic", &Classes::Parallax.channels(), &ok, input), Ok(()));
        let e = check_head("semantic", &Classes::Coco.channels(), &ok, input).expect_err("six is not COCO's 133");
        assert!(e.contains("expected [1, 133, h, w]"), "{e}");
        let too_many = [1, parallax as i64 + 1, 60, 80];
        let e =
            check_head("semantic", &Classes::Parallax.channels(), &too_many, input).expect_err("more than there are");
        assert!(e.contains(&format!("expected [1, 2 to {parallax}, h, w]")), "{e}");
    }

    #[test]
    fn the_two_by_two_average_rounds_half_to_even_like_the_general_one() {
        // 8 × 4 into 4 × 2 (the fast path) against the mean computed in floats.
        let rgb: Vec<u8> = (0..8 * 4 * 3).map(|i: u32| ((i * 37 + i / 5) % 256) as u8).collect();
        let mut input = Array4::zeros((1, 3, 2, 4));
        area_average(&rgb, 8, 4, &mut input);
        for (c, y, x) in (0..3).flat_map(|c| (0..2).flat_map(move |y| (0..4).map(move |x| (c, y, x)))) {
            let at = |dy: usize, dx: usize| rgb[((2 * y + dy) * 8 + 2 * x + dx) * 3 + c] as f32;
            let mean = (at(0, 0) + at(0, 1) + at(1, 0) + at(1, 1)) / 4.0;
            assert_eq!(input[[0, c, y, x]], mean.round_ties_even() / 255.0, "channel {c} at ({x}, {y})");
        }
        // Ties: 1.5 rounds to 2, 2.5 to 2 (the pixels of each block are 1, 2, 1, 2 and 2, 3, 2, 3).
        let px = |v: u8| [v, v, v];
        let rgb: Vec<u8> = [1, 2, 2, 3, 1, 2, 2, 3].into_iter().flat_map(px).collect();
        let mut input = Array4::zeros((1, 3, 1, 2));
        area_average(&rgb, 4, 2, &mut input);
        assert_eq!((input[[0, 1, 0, 0]], input[[0, 1, 0, 1]]), (2.0 / 255.0, 2.0 / 255.0));
    }

    #[test]
    fn other_sizes_average_each_output_pixels_own_span() {
        // Output pixel i of n over `full` source pixels covers [i·full/n, (i+1)·full/n), and at
        // least one pixel when the source is the smaller.
        let span = |i: usize, full: usize, n: usize| (i * full / n, ((i + 1) * full / n).max(i * full / n + 1));
        let sizes = [
            ((5, 3), (2, 1)), // not a multiple
            ((4, 3), (2, 1)), // twice as wide, three times as tall
            ((6, 2), (2, 1)), // three times as wide, twice as tall
            ((5, 5), (2, 2)), // not a multiple, two rows
            ((5, 4), (3, 2)), // twice as tall only
            ((1, 2), (2, 1)), // narrower than the input
            ((4, 1), (2, 2)), // shorter than the input
            ((2, 1), (5, 1)), // 2.5 times as wide: some output pixels share a source pixel
        ];
        for ((fw, fh), (w, h)) in sizes {
            let rgb: Vec<u8> = (0..fw * fh * 3).map(|i| (i * 11 % 97 + 1) as u8).collect();
            let mut input = Array4::zeros((1, 3, h, w));
            area_average(&rgb, fw, fh, &mut input);
            for (c, y, x) in (0..3).flat_map(|c| (0..h).flat_map(move |y| (0..w).map(move |x| (c, y, x)))) {
                let ((x0, x1), (y0, y1)) = (span(x, fw, w), span(y, fh, h));
                let values: Vec<f32> = (y0..y1)
                    .flat_map(|py| (x0..x1).map(move |px| (py, px)))
                    .map(|(py, px)| rgb[(py * fw + px) * 3 + c] as f32)
                    .collect();
                let mean = values.iter().sum::<f32>() / values.len() as f32;
                assert_eq!(
                    input[[0, c, y, x]],
                    mean.round_ties_even() / 255.0,
                    "{fw} x {fh}: channel {c} at ({x}, {y})"
                );
            }
        }
    }

    #[test]
    fn upsampling_by_an_integer_factor_repeats_each_label_as_a_block() {
        use parallax_types::Segment;
        let small = Segmentation {
            width: 3,
            height: 2,
            labels: vec![1, 0, 2, 1, 1, 2],
            segments: vec![Segment { label: 1, class: 3, area: 3 }, Segment { label: 2, class: 4, area: 2 }],
        };
        let big = upsample(&small, 6, 4);
        let rows: Vec<&[u16]> = big.labels.chunks_exact(6).collect();
        assert_eq!(rows, [[1, 1, 0, 0, 2, 2], [1, 1, 0, 0, 2, 2], [1, 1, 1, 1, 2, 2], [1, 1, 1, 1, 2, 2]]);
        assert_eq!(big.segments.iter().map(|s| s.area).collect::<Vec<_>>(), [12, 8]);
        // Three times as wide, twice as tall: blocks of 3 × 2, areas × 6.
        let wide = upsample(&small, 9, 4);
        assert_eq!(wide.labels[..9], [1, 1, 1, 0, 0, 0, 2, 2, 2]);
        assert_eq!(wide.labels[18..27], [1, 1, 1, 1, 1, 1, 2, 2, 2]);
        assert_eq!(wide.segments.iter().map(|s| s.area).collect::<Vec<_>>(), [18, 12]);
        // A multiple in one direction only, and smaller than the source: nearest neighbour.
        let mixed = upsample(&small, 6, 3);
        assert_eq!(mixed.labels, [1, 1, 0, 0, 2, 2, 1, 1, 0, 0, 2, 2, 1, 1, 1, 1, 2, 2]);
        assert_eq!(mixed.segments.iter().map(|s| s.area).collect::<Vec<_>>(), [8, 6]);
        // A multiple one way, smaller or not a multiple the other: nearest neighbour.
        assert_eq!(upsample(&small, 2, 2).labels, [1, 0, 1, 1]);
        assert_eq!(upsample(&small, 4, 2).labels, [1, 1, 0, 2, 1, 1, 1, 2]);
        assert_eq!(upsample(&small, 6, 1).labels, [1, 1, 0, 0, 2, 2]);
        let down = upsample(&small, 2, 1);
        assert_eq!((down.labels, down.segments.iter().map(|s| s.area).collect::<Vec<_>>()), (vec![1, 0], vec![1, 0]));
        // Not a multiple: nearest neighbour, areas counted.
        let odd = upsample(&small, 4, 3);
        assert_eq!(odd.labels, [1, 1, 0, 2, 1, 1, 0, 2, 1, 1, 1, 2]);
        assert_eq!(odd.segments.iter().map(|s| s.area).collect::<Vec<_>>(), [7, 3]);
    }

    #[test]
    fn area_average_matches_the_training_preprocessing() {
        // A 4×2 image into 2×1: blocks (1, 2, 1, 2) → 1.5 → 2 and (0, 1, 0, 1) → 0.5 → 0.
        let px = |v: u8| [v, v, v];
        let rgb: Vec<u8> = [1, 2, 0, 1, 1, 2, 0, 1].into_iter().flat_map(px).collect();
        let mut input = Array4::zeros((1, 3, 1, 2));
        area_average(&rgb, 4, 2, &mut input);
        assert_eq!(input[[0, 0, 0, 0]], 2.0 / 255.0);
        assert_eq!(input[[0, 2, 0, 1]], 0.0);
    }
}
