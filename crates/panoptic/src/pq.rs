//! Panoptic quality (Kirillov et al.), as COCO's `pq_compute` defines it: a predicted and a
//! ground-truth segment of the same category match when their IoU exceeds 0.5 (the union
//! leaves out the predicted pixels on void); unmatched ground truth is a false negative;
//! an unmatched prediction is a false positive unless more than half of it lies on void.

use std::collections::HashMap;

/// Per-category sums.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Counts {
    pub tp: u32,
    pub fp: u32,
    pub fn_: u32,
    pub iou_sum: f64,
}

/// PQ, SQ and RQ of one category or the mean over categories.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Quality {
    pub pq: f64,
    pub sq: f64,
    pub rq: f64,
}

impl Counts {
    pub fn quality(&self) -> Quality {
        let denom = self.tp as f64 + 0.5 * self.fp as f64 + 0.5 * self.fn_ as f64;
        if denom == 0.0 {
            return Quality::default();
        }
        let sq = if self.tp > 0 { self.iou_sum / self.tp as f64 } else { 0.0 };
        let rq = self.tp as f64 / denom;
        Quality { pq: sq * rq, sq, rq }
    }
}

/// Accumulates PQ over images, per category.
#[derive(Debug, Clone, Default)]
pub struct PanopticQuality {
    pub per_category: HashMap<u8, Counts>,
}

/// One image's panoptic labelling: a segment id per pixel (0 = void / unlabelled) and the
/// category of each segment id.
pub struct Labelling<'a> {
    pub ids: &'a [u32],
    pub categories: &'a HashMap<u32, u8>,
}

impl PanopticQuality {
    /// Adds one image (ground truth and prediction of the same size).
    pub fn add(&mut self, truth: &Labelling, pred: &Labelling) {
        assert_eq!(truth.ids.len(), pred.ids.len(), "same image size");
        let mut area_gt: HashMap<u32, u32> = HashMap::new();
        let mut area_pred: HashMap<u32, u32> = HashMap::new();
        let mut inter: HashMap<(u32, u32), u32> = HashMap::new();
        for (&g, &p) in truth.ids.iter().zip(pred.ids) {
            *area_gt.entry(g).or_default() += 1;
            *area_pred.entry(p).or_default() += 1;
            *inter.entry((g, p)).or_default() += 1;
        }
        let mut matched_gt = std::collections::HashSet::new();
        let mut matched_pred = std::collections::HashSet::new();
        for (&(g, p), &i) in &inter {
            if g == 0 || p == 0 {
                continue;
            }
            let (Some(&cg), Some(&cp)) = (truth.categories.get(&g), pred.categories.get(&p)) else { continue };
            if cg != cp {
                continue;
            }
            let void_in_pred = inter.get(&(0, p)).copied().unwrap_or(0);
            let union = area_gt[&g] + area_pred[&p] - i - void_in_pred;
            let iou = i as f64 / union as f64;
            if iou > 0.5 {
                let c = self.per_category.entry(cg).or_default();
                c.tp += 1;
                c.iou_sum += iou;
                matched_gt.insert(g);
                matched_pred.insert(p);
            }
        }
        for (&g, &cat) in truth.categories {
            if area_gt.contains_key(&g) && !matched_gt.contains(&g) {
                self.per_category.entry(cat).or_default().fn_ += 1;
            }
        }
        for (&p, &cat) in pred.categories {
            let Some(&a) = area_pred.get(&p) else { continue };
            if matched_pred.contains(&p) {
                continue;
            }
            let on_void = inter.get(&(0, p)).copied().unwrap_or(0);
            if on_void * 2 > a {
                continue;
            }
            self.per_category.entry(cat).or_default().fp += 1;
        }
    }

    /// Mean PQ/SQ/RQ over the categories seen (in ground truth or predictions).
    pub fn overall(&self) -> Quality {
        let qs: Vec<Quality> = self.per_category.values().map(Counts::quality).collect();
        let n = qs.len().max(1) as f64;
        Quality {
            pq: qs.iter().map(|q| q.pq).sum::<f64>() / n,
            sq: qs.iter().map(|q| q.sq).sum::<f64>() / n,
            rq: qs.iter().map(|q| q.rq).sum::<f64>() / n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perfect_prediction_scores_one() {
        let ids = [0, 1, 1, 2, 2, 2];
        let cats = HashMap::from([(1, 3), (2, 1)]);
        let mut pq = PanopticQuality::default();
        pq.add(&Labelling { ids: &ids, categories: &cats }, &Labelling { ids: &ids, categories: &cats });
        assert_eq!(pq.overall(), Quality { pq: 1.0, sq: 1.0, rq: 1.0 });
    }

    #[test]
    fn partial_overlap_and_unmatched_segments() {
        // GT: segment 1 (cat 3) = 4 px, segment 2 (cat 3) = 2 px. Prediction: 10 covers 3 of
        // segment 1 plus 1 px of void; 11 covers segment 2 but with the wrong category.
        let gt = [1, 1, 1, 1, 2, 2, 0, 0];
        let pr = [10, 10, 10, 0, 11, 11, 10, 0];
        let gc = HashMap::from([(1, 3), (2, 3)]);
        let pc = HashMap::from([(10, 3), (11, 4)]);
        let mut pq = PanopticQuality::default();
        pq.add(&Labelling { ids: &gt, categories: &gc }, &Labelling { ids: &pr, categories: &pc });
        // IoU(1, 10) = 3 / (4 + 4 − 3 − 1) = 0.75: a match. Segment 2 is a FN; 11 a FP (cat 4).
        let c3 = pq.per_category[&3];
        assert_eq!((c3.tp, c3.fp, c3.fn_), (1, 0, 1));
        assert!((c3.iou_sum - 0.75).abs() < 1e-12);
        let q3 = c3.quality();
        assert!((q3.rq - 1.0 / 1.5).abs() < 1e-12 && (q3.pq - 0.5).abs() < 1e-12);
        assert_eq!(pq.per_category[&4].fp, 1);
    }
}
