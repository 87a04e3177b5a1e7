//! Per-feature statistics as lerobot stores them: min, max, mean, std, count and the quantiles
//! q01, q10, q50, q90, q99; per episode, and aggregated over a dataset.

use serde_json::{Map, Value, json};

/// Quantile levels, with the key each is stored under.
pub const QUANTILES: [(&str, f64); 5] = [("q01", 0.01), ("q10", 0.10), ("q50", 0.50), ("q90", 0.90), ("q99", 0.99)];

/// Statistics of one feature; vectors hold one value per channel or dimension.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureStats {
    pub min: Vec<f64>,
    pub max: Vec<f64>,
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
    pub count: u64,
    /// One vector per entry of [`QUANTILES`].
    pub quantiles: [Vec<f64>; 5],
    /// Whether values are per image channel (stored shaped `[3, 1, 1]`).
    pub image: bool,
}

impl FeatureStats {
    /// Statistics of `rows` (one row per frame, one column per dimension).
    pub fn of_rows(rows: &[Vec<f64>]) -> FeatureStats {
        let dims = rows.first().map_or(0, Vec::len);
        let mut columns: Vec<Vec<f64>> = (0..dims).map(|d| rows.iter().map(|row| row[d]).collect()).collect();
        let mut stats = FeatureStats::empty(dims, rows.len() as u64, false);
        for (d, column) in columns.iter_mut().enumerate() {
            column.sort_by(f64::total_cmp);
            let n = column.len() as f64;
            let mean = column.iter().sum::<f64>() / n;
            let var = column.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
            stats.min[d] = column[0];
            stats.max[d] = column[column.len() - 1];
            stats.mean[d] = mean;
            stats.std[d] = var.sqrt();
            for (q, (_, level)) in QUANTILES.iter().enumerate() {
                stats.quantiles[q][d] = interpolated_quantile(column, *level);
            }
        }
        stats
    }

    /// Statistics of 8-bit RGB images, per channel, on values scaled to [0, 1] (as lerobot).
    /// Exact: quantiles come from a 256-bin histogram per channel.
    pub fn of_images<'a>(images: impl Iterator<Item = &'a [u8]>) -> FeatureStats {
        let mut histograms = [[0u64; 256]; 3];
        let mut frames = 0u64;
        for rgb in images {
            frames += 1;
            for pixel in rgb.chunks_exact(3) {
                for c in 0..3 {
                    histograms[c][pixel[c] as usize] += 1;
                }
            }
        }
        let mut stats = FeatureStats::empty(3, frames, true);
        for (c, histogram) in histograms.iter().enumerate() {
            let total: u64 = histogram.iter().sum();
            if total == 0 {
                continue;
            }
            let value = |bin: usize| bin as f64 / 255.0;
            let mean = histogram.iter().enumerate().map(|(b, &n)| value(b) * n as f64).sum::<f64>() / total as f64;
            let var = histogram.iter().enumerate().map(|(b, &n)| (value(b) - mean).powi(2) * n as f64).sum::<f64>() / total as f64;
            stats.min[c] = value(histogram.iter().position(|&n| n > 0).unwrap_or(0));
            stats.max[c] = value(histogram.iter().rposition(|&n| n > 0).unwrap_or(0));
            stats.mean[c] = mean;
            stats.std[c] = var.sqrt();
            for (q, (_, level)) in QUANTILES.iter().enumerate() {
                let rank = (level * (total - 1) as f64).round() as u64;
                let mut seen = 0;
                for (bin, &n) in histogram.iter().enumerate() {
                    seen += n;
                    if seen > rank {
                        stats.quantiles[q][c] = value(bin);
                        break;
                    }
                }
            }
        }
        stats
    }

    fn empty(dims: usize, count: u64, image: bool) -> FeatureStats {
        FeatureStats {
            min: vec![0.0; dims],
            max: vec![0.0; dims],
            mean: vec![0.0; dims],
            std: vec![0.0; dims],
            count,
            quantiles: std::array::from_fn(|_| vec![0.0; dims]),
            image,
        }
    }

    pub fn dims(&self) -> usize {
        self.mean.len()
    }

    /// Combines per-episode statistics like lerobot's `aggregate_stats`: count-weighted means
    /// and quantiles, pooled variance, global min and max.
    pub fn aggregate(parts: &[&FeatureStats]) -> Option<FeatureStats> {
        let first = parts.first()?;
        let dims = first.dims();
        let total: u64 = parts.iter().map(|p| p.count).sum();
        let mut out = FeatureStats::empty(dims, total, first.image);
        if total == 0 {
            return Some(out);
        }
        for d in 0..dims {
            let weight = |p: &FeatureStats| p.count as f64 / total as f64;
            let mean: f64 = parts.iter().map(|p| weight(p) * p.mean[d]).sum();
            let var: f64 = parts.iter().map(|p| weight(p) * (p.std[d].powi(2) + (p.mean[d] - mean).powi(2))).sum();
            out.mean[d] = mean;
            out.std[d] = var.max(0.0).sqrt();
            out.min[d] = parts.iter().map(|p| p.min[d]).fold(f64::INFINITY, f64::min);
            out.max[d] = parts.iter().map(|p| p.max[d]).fold(f64::NEG_INFINITY, f64::max);
            for q in 0..QUANTILES.len() {
                out.quantiles[q][d] = parts.iter().map(|p| weight(p) * p.quantiles[q][d]).sum();
            }
        }
        Some(out)
    }

    /// The `stats.json` form: `{min: [...], max: [...], ..., count: [n]}`.
    pub fn to_json(&self) -> Value {
        let shape =
            |values: &[f64]| -> Value { if self.image { Value::Array(values.iter().map(|v| json!([[v]])).collect()) } else { json!(values) } };
        let mut map = Map::new();
        map.insert("min".into(), shape(&self.min));
        map.insert("max".into(), shape(&self.max));
        map.insert("mean".into(), shape(&self.mean));
        map.insert("std".into(), shape(&self.std));
        map.insert("count".into(), json!([self.count]));
        for (q, (key, _)) in QUANTILES.iter().enumerate() {
            map.insert((*key).into(), shape(&self.quantiles[q]));
        }
        Value::Object(map)
    }
}

/// numpy's default ("linear") quantile of sorted values.
fn interpolated_quantile(sorted: &[f64], level: f64) -> f64 {
    let position = level * (sorted.len() - 1) as f64;
    let low = position.floor() as usize;
    let high = position.ceil() as usize;
    let fraction = position - low as f64;
    sorted[low] + fraction * (sorted[high] - sorted[low])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_stats_match_numpy_conventions() {
        let rows: Vec<Vec<f64>> = (0..=100).map(|v| vec![f64::from(v), 1.0]).collect();
        let stats = FeatureStats::of_rows(&rows);
        assert_eq!(stats.min, vec![0.0, 1.0]);
        assert_eq!(stats.max, vec![100.0, 1.0]);
        assert!((stats.mean[0] - 50.0).abs() < 1e-12);
        assert!((stats.quantiles[0][0] - 1.0).abs() < 1e-12);
        assert!((stats.quantiles[2][0] - 50.0).abs() < 1e-12);
        assert_eq!(stats.std[1], 0.0);
        assert_eq!(stats.count, 101);
    }

    #[test]
    fn aggregate_equals_stats_of_the_union() {
        let a: Vec<Vec<f64>> = (0..10).map(|v| vec![f64::from(v)]).collect();
        let b: Vec<Vec<f64>> = (10..30).map(|v| vec![f64::from(v) * 0.5]).collect();
        let union: Vec<Vec<f64>> = a.iter().chain(&b).cloned().collect();
        let merged = FeatureStats::aggregate(&[&FeatureStats::of_rows(&a), &FeatureStats::of_rows(&b)]).unwrap();
        let direct = FeatureStats::of_rows(&union);
        assert_eq!(merged.count, 30);
        assert!((merged.mean[0] - direct.mean[0]).abs() < 1e-9);
        assert!((merged.std[0] - direct.std[0]).abs() < 1e-9);
        assert_eq!(merged.min, direct.min);
        assert_eq!(merged.max, direct.max);
    }

    #[test]
    fn image_stats_are_per_channel_in_unit_range() {
        // Two 1x2 images: red channel always 255, green 0 and 255, blue 0.
        let images = [vec![255u8, 0, 0, 255, 255, 0], vec![255, 0, 0, 255, 255, 0]];
        let stats = FeatureStats::of_images(images.iter().map(|i| i.as_slice()));
        assert_eq!(stats.count, 2);
        assert_eq!(stats.mean, vec![1.0, 0.5, 0.0]);
        assert_eq!(stats.max, vec![1.0, 1.0, 0.0]);
        assert!((stats.std[1] - 0.5).abs() < 1e-12);
        assert_eq!(stats.to_json()["mean"], json!([[[1.0]], [[0.5]], [[0.0]]]));
    }
}
