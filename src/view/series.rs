//! From history to chart points: the points of one quantity within the shown span, thinned to at
//! most two per column (its lowest and highest there), so that drawing a chart costs the same
//! whether its window holds 200 ticks or 6000, and a one-tick spike still shows.

use super::history::Span;

/// The finite points (t, y) of `points` that fall within `span`, at most two per bucket of
/// `buckets` equal stretches of time (the lowest and the highest, in time order).
pub fn thin(
    points: impl IntoIterator<Item = (f64, f64)>,
    span: &Span,
    buckets: usize,
) -> Vec<(f64, f64)> {
    let buckets = buckets.max(1);
    let mut thinned = Vec::with_capacity(2 * buckets + 2);
    type Point = (f64, f64);
    // (bucket, lowest, highest) of the bucket being filled
    let mut current: Option<(usize, Point, Point)> = None;
    let flush = |thinned: &mut Vec<(f64, f64)>, low: (f64, f64), high: (f64, f64)| {
        let (first, second) = if low.0 <= high.0 {
            (low, high)
        } else {
            (high, low)
        };
        thinned.push(first);
        if second != first {
            thinned.push(second);
        }
    };
    for point @ (t, y) in points {
        if !y.is_finite() || !span.contains(t) {
            continue;
        }
        let bucket = ((t - span.start_s) / span.window_s() * buckets as f64) as usize;
        match &mut current {
            Some((b, low, high)) if *b == bucket => {
                if y < low.1 {
                    *low = point;
                }
                if y > high.1 {
                    *high = point;
                }
            }
            _ => {
                if let Some((_, low, high)) = current {
                    flush(&mut thinned, low, high);
                }
                current = Some((bucket, point, point));
            }
        }
    }
    if let Some((_, low, high)) = current {
        flush(&mut thinned, low, high);
    }
    thinned
}

/// `value` on a log10 axis; None for what a log axis cannot show (zero, negative, not finite).
pub fn log10(value: f64) -> Option<f64> {
    (value > 0.0 && value.is_finite()).then(|| value.log10())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn span(start_s: f64, end_s: f64) -> Span {
        Span {
            start_s,
            end_s,
            newest_s: end_s,
            filled: 1.0,
        }
    }

    #[test]
    fn thinning_keeps_each_buckets_extremes_in_time_order() {
        // 1000 points over 10 s, a spike at 4.005 s, thinned to 10 buckets of 1 s.
        let points = (0..1000).map(|i| {
            let t = i as f64 * 0.01;
            (t, if i == 400 { 9.0 } else { (t * 3.0).sin() })
        });
        let thinned = thin(points, &span(0.0, 10.0), 10);
        assert!(thinned.len() <= 20, "{}", thinned.len());
        assert!(thinned.windows(2).all(|w| w[0].0 < w[1].0), "{thinned:?}");
        assert!(thinned.contains(&(4.0, 9.0)), "{thinned:?}");
        let lowest = thinned.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        assert!((lowest + 1.0).abs() < 1e-3, "{lowest}");
    }

    #[test]
    fn thinning_drops_what_is_outside_the_span_or_not_finite() {
        let points = [(1.0, 1.0), (2.5, f64::NAN), (3.0, 2.0), (12.0, 5.0)];
        assert_eq!(
            thin(points, &span(2.0, 10.0), 100),
            vec![(3.0, 2.0)],
            "only the point inside and finite"
        );
        assert_eq!(log10(100.0), Some(2.0));
        assert_eq!(log10(0.0), None);
    }
}
