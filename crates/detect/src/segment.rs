//! Segmentation: the panoptic labelling of the left image that the detector starts from.

use parallax_scene::class;
use parallax_types::{Segment, SegmentError, Segmentation, Segmenter, StereoFrame};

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
