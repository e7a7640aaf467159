//! A median in bounded memory: exact while it has seen at most [`EXACT_LIMIT`] values (the mean
//! of the two middle ones for an even count), then a log-bucketed sketch with relative error at
//! most [`RELATIVE_ERROR`] (DDSketch's scheme), whose size depends on the spread of the values,
//! not on their number. Values are the sweep's non-negative figures (RMS errors, times).

use std::collections::BTreeMap;

/// Values kept exactly before switching to the sketch.
pub const EXACT_LIMIT: usize = 4096;
/// Largest relative error of a median from the sketch.
pub const RELATIVE_ERROR: f64 = 1e-4;

#[derive(Debug, Clone)]
pub enum Median {
    Exact(Vec<f64>),
    Sketch {
        /// Count of values in `(gamma^(i-1), gamma^i]` by `i`.
        buckets: BTreeMap<i32, u64>,
        /// Values `<= 0`.
        zeros: u64,
        count: u64,
    },
}

impl Default for Median {
    fn default() -> Self {
        Median::Exact(Vec::new())
    }
}

fn gamma() -> f64 {
    (1.0 + RELATIVE_ERROR) / (1.0 - RELATIVE_ERROR)
}

impl Median {
    pub fn add(&mut self, value: f64) {
        if !value.is_finite() {
            return;
        }
        match self {
            Median::Exact(values) if values.len() < EXACT_LIMIT => values.push(value),
            Median::Exact(values) => {
                let values = std::mem::take(values);
                *self = Median::Sketch {
                    buckets: BTreeMap::new(),
                    zeros: 0,
                    count: 0,
                };
                for v in values.into_iter().chain([value]) {
                    self.add(v);
                }
            }
            Median::Sketch {
                buckets,
                zeros,
                count,
            } => {
                *count += 1;
                if value <= 0.0 {
                    *zeros += 1;
                } else {
                    let i = (value.ln() / gamma().ln()).ceil() as i32;
                    *buckets.entry(i).or_default() += 1;
                }
            }
        }
    }

    pub fn get(&self) -> Option<f64> {
        match self {
            Median::Exact(values) => {
                let mut v = values.clone();
                v.sort_by(f64::total_cmp);
                let n = v.len();
                match n {
                    0 => None,
                    _ if n % 2 == 1 => Some(v[n / 2]),
                    _ => Some(0.5 * (v[n / 2 - 1] + v[n / 2])),
                }
            }
            Median::Sketch {
                buckets,
                zeros,
                count,
            } => {
                let rank = count.div_ceil(2);
                if rank <= *zeros {
                    return Some(0.0);
                }
                let mut seen = *zeros;
                buckets.iter().find_map(|(&i, &n)| {
                    seen += n;
                    (seen >= rank).then(|| 2.0 * gamma().powi(i) / (gamma() + 1.0))
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_for_few_values() {
        let mut m = Median::default();
        assert_eq!(m.get(), None);
        for v in [3.0, 1.0, 2.0, 10.0] {
            m.add(v);
        }
        assert_eq!(m.get(), Some(2.5));
    }

    #[test]
    fn within_the_relative_error_for_many_values() {
        let mut m = Median::default();
        let n = 100_001u64;
        for i in 0..n {
            // A permutation of 1..=n, so the median is (n + 1) / 2.
            m.add(((i * 7919) % n + 1) as f64 * 1e-3);
        }
        assert!(matches!(m, Median::Sketch { .. }));
        let got = m.get().unwrap();
        let want = (n + 1) as f64 / 2.0 * 1e-3;
        assert!(
            (got / want - 1.0).abs() <= RELATIVE_ERROR,
            "{got} vs {want}"
        );
    }
}
