//! Calibration of a verifier against the oracle's labels on the same episodes: confusion matrix,
//! precision and recall of success, AUROC of the scores, Spearman correlation with the oracle's
//! scores, and the gamma with the best precision at a chosen recall.

use serde::Serialize;

/// One episode judged by both: (verifier score, oracle score, oracle success).
#[derive(Debug, Clone, Copy)]
pub struct Paired {
    pub score: f32,
    pub oracle_score: f32,
    pub oracle_success: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Calibration {
    pub episodes: usize,
    pub gamma: f32,
    /// At `gamma`: admitted successes, admitted failures, rejected successes, rejected failures.
    pub true_positives: usize,
    pub false_positives: usize,
    pub false_negatives: usize,
    pub true_negatives: usize,
    pub precision: Option<f64>,
    pub recall: Option<f64>,
    /// Probability a random success outscores a random failure (ties count half).
    pub auroc: Option<f64>,
    pub spearman: Option<f64>,
    /// The gamma with the highest precision among those reaching `target_recall`.
    pub best_gamma: Option<f32>,
    pub best_gamma_precision: Option<f64>,
    pub target_recall: f64,
}

pub fn calibrate(pairs: &[Paired], gamma: f32, target_recall: f64) -> Calibration {
    let counts = |g: f32| {
        let mut c = (0, 0, 0, 0);
        for p in pairs {
            match (p.score >= g, p.oracle_success) {
                (true, true) => c.0 += 1,
                (true, false) => c.1 += 1,
                (false, true) => c.2 += 1,
                (false, false) => c.3 += 1,
            }
        }
        c
    };
    let ratio = |a: usize, b: usize| (a + b > 0).then(|| a as f64 / (a + b) as f64);
    let (tp, fp, fn_, tn) = counts(gamma);
    let successes: Vec<f32> = pairs.iter().filter(|p| p.oracle_success).map(|p| p.score).collect();
    let failures: Vec<f32> = pairs.iter().filter(|p| !p.oracle_success).map(|p| p.score).collect();
    let auroc = (!successes.is_empty() && !failures.is_empty()).then(|| {
        let mut wins = 0.0;
        for s in &successes {
            for f in &failures {
                wins += if s > f {
                    1.0
                } else if s == f {
                    0.5
                } else {
                    0.0
                };
            }
        }
        wins / (successes.len() * failures.len()) as f64
    });
    let mut candidates: Vec<f32> = pairs.iter().map(|p| p.score).collect();
    candidates.sort_by(f32::total_cmp);
    candidates.dedup();
    let mut best: Option<(f32, f64)> = None;
    for g in candidates {
        let (tp, fp, fn_, _) = counts(g);
        let (Some(precision), Some(recall)) = (ratio(tp, fp), ratio(tp, fn_)) else { continue };
        if recall >= target_recall && best.is_none_or(|(_, p)| precision > p) {
            best = Some((g, precision));
        }
    }
    Calibration {
        episodes: pairs.len(),
        gamma,
        true_positives: tp,
        false_positives: fp,
        false_negatives: fn_,
        true_negatives: tn,
        precision: ratio(tp, fp),
        recall: ratio(tp, fn_),
        auroc,
        spearman: spearman(
            &pairs.iter().map(|p| f64::from(p.score)).collect::<Vec<_>>(),
            &pairs.iter().map(|p| f64::from(p.oracle_score)).collect::<Vec<_>>(),
        ),
        best_gamma: best.map(|(g, _)| g),
        best_gamma_precision: best.map(|(_, p)| p),
        target_recall,
    }
}

/// Average ranks (ties share their mean rank).
fn ranks(values: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut out = vec![0.0; values.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && values[order[j + 1]] == values[order[i]] {
            j += 1;
        }
        let rank = (i + j) as f64 / 2.0 + 1.0;
        for k in i..=j {
            out[order[k]] = rank;
        }
        i = j + 1;
    }
    out
}

/// Spearman's rank correlation (Pearson on average ranks); `None` when either side is constant.
pub fn spearman(a: &[f64], b: &[f64]) -> Option<f64> {
    let (ra, rb) = (ranks(a), ranks(b));
    let n = ra.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = rb.iter().map(|y| (y - mb).powi(2)).sum();
    (va > 0.0 && vb > 0.0).then(|| cov / (va * vb).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_calibration() {
        let pair = |score, oracle_score, oracle_success| Paired { score, oracle_score, oracle_success };
        // Two successes (scores 9, 5), two failures (scores 6, 1).
        let pairs = [pair(9.0, 9.0, true), pair(5.0, 8.0, true), pair(6.0, 0.0, false), pair(1.0, 0.0, false)];
        let c = calibrate(&pairs, 6.0, 1.0);
        assert_eq!((c.true_positives, c.false_positives, c.false_negatives, c.true_negatives), (1, 1, 1, 1));
        assert_eq!(c.precision, Some(0.5));
        assert_eq!(c.recall, Some(0.5));
        // Success-vs-failure pairs: 9>6, 9>1, 5<6, 5>1: 3 of 4.
        assert_eq!(c.auroc, Some(0.75));
        // Full recall needs gamma <= 5: precision 2/3 at gamma 5.
        assert_eq!(c.best_gamma, Some(5.0));
        assert!((c.best_gamma_precision.unwrap() - 2.0 / 3.0).abs() < 1e-12);
        // Identical orderings correlate perfectly; ties are averaged.
        assert!((spearman(&[1.0, 2.0, 3.0], &[10.0, 20.0, 30.0]).unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(ranks(&[3.0, 1.0, 3.0]), vec![2.5, 1.0, 2.5]);
    }
}
