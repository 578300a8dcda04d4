//! Segmentation: the panoptic labelling of the left image that the detector starts from.

use parallax_render::StereoFrame;
use parallax_scene::class;

/// One segment of a [`Segmentation`] (a thing instance or a stuff region).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Segment {
    /// The label value its pixels carry in [`Segmentation::labels`].
    pub label: u16,
    /// Semantic class (see `parallax_scene::class`).
    pub class: u8,
    /// Number of pixels.
    pub area: u32,
}

/// A panoptic segmentation of the left image: one label per pixel (0 = unlabelled).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Segmentation {
    pub width: u32,
    pub height: u32,
    pub labels: Vec<u16>,
    pub segments: Vec<Segment>,
}

impl Segmentation {
    /// A segmentation given as a label image (e.g. a PNG from another tool): every distinct
    /// non-zero value is one object, of class `class`; 0 is unlabelled.
    pub fn from_label_image(values: &[u32], width: u32, height: u32, class: u8) -> Segmentation {
        let mut ids = std::collections::BTreeMap::new();
        let labels: Vec<u16> = values
            .iter()
            .map(|&v| {
                if v == 0 {
                    return 0;
                }
                let next = ids.len() as u16 + 1;
                *ids.entry(v).or_insert(next)
            })
            .collect();
        let mut area = vec![0u32; ids.len() + 1];
        for &l in &labels {
            area[l as usize] += 1;
        }
        let segments =
            (1..=ids.len() as u16).map(|label| Segment { label, class, area: area[label as usize] }).collect();
        Segmentation { width, height, labels, segments }
    }
}

/// A segmenter failed on a frame (e.g. its inference runtime reported an error).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SegmentError(pub String);
impl std::fmt::Display for SegmentError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "segmentation failed: {}", self.0)
    }
}
impl std::error::Error for SegmentError {}

/// Turns a left image into a [`Segmentation`]. Implementations: [`GtSegmenter`] (oracle)
/// here, the learned one in `parallax-panoptic`.
pub trait Segmenter {
    /// Short name recorded with each run (`gt`, `learned:panoptic.onnx`, …).
    fn name(&self) -> &str;
    fn segment(&mut self, frame: &StereoFrame) -> Result<Segmentation, SegmentError>;
}

/// The oracle: segments straight from the renderer's instance and class ids.
/// Each obstacle instance is a segment (label = instance id); the ground is one stuff
/// segment (label [`GtSegmenter::GROUND_LABEL`]); the sky is unlabelled.
#[derive(Debug, Default, Clone)]
pub struct GtSegmenter;

impl GtSegmenter {
    pub const GROUND_LABEL: u16 = u16::MAX;
}

impl Segmenter for GtSegmenter {
    fn name(&self) -> &str {
        "gt"
    }

    fn segment(&mut self, frame: &StereoFrame) -> Result<Segmentation, SegmentError> {
        let img = &frame.left;
        let mut area: Vec<u32> = Vec::new();
        let mut class_of: Vec<u8> = Vec::new();
        let mut ground = 0u32;
        let labels = img
            .instance
            .iter()
            .zip(&img.class)
            .map(|(&inst, &c)| match (inst, c) {
                (_, class::NONE) => 0,
                (0, _) => {
                    ground += 1;
                    Self::GROUND_LABEL
                }
                (i, c) => {
                    let k = i as usize;
                    if area.len() <= k {
                        area.resize(k + 1, 0);
                        class_of.resize(k + 1, 0);
                    }
                    area[k] += 1;
                    class_of[k] = c;
                    i
                }
            })
            .collect();
        let mut segments: Vec<Segment> = area
            .iter()
            .enumerate()
            .filter(|(_, a)| **a > 0)
            .map(|(k, &a)| Segment { label: k as u16, class: class_of[k], area: a })
            .collect();
        if ground > 0 {
            segments.push(Segment { label: Self::GROUND_LABEL, class: class::GROUND, area: ground });
        }
        Ok(Segmentation { width: frame.intrinsics.width, height: frame.intrinsics.height, labels, segments })
    }
}
