//! A path so far, for the views that draw one (the Foxglove scene, the ROS 2 mirror): the
//! points offered, thinned by halves so that it never holds more than its capacity and stays
//! whole from the first point to the newest, coarser as it grows.

/// The points of a path, at most `capacity`.
#[derive(Debug, Clone)]
pub struct Trail {
    points: Vec<(f64, f64, f64)>,
    capacity: usize,
    /// Only every `stride`-th point offered is kept.
    stride: u64,
    offered: u64,
}

impl Trail {
    /// An empty trail of at most `capacity` points (at least 2).
    pub fn new(capacity: usize) -> Trail {
        Trail {
            points: Vec::new(),
            capacity: capacity.max(2),
            stride: 1,
            offered: 0,
        }
    }

    /// Offers the pose (x, y, θ): kept when it falls on the stride.
    pub fn push(&mut self, x: f64, y: f64, theta: f64) {
        if self.offered.is_multiple_of(self.stride) {
            if self.points.len() == self.capacity {
                let mut i = 0;
                self.points.retain(|_| {
                    i += 1;
                    i % 2 == 1
                });
                self.stride *= 2;
            }
            self.points.push((x, y, theta));
        }
        self.offered += 1;
    }

    /// The points kept, oldest first, as (x, y, θ).
    pub fn points(&self) -> &[(f64, f64, f64)] {
        &self.points
    }

    /// How many points were offered so far.
    pub fn offered(&self) -> u64 {
        self.offered
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_trail_thins_by_halves_and_keeps_its_ends_and_its_order() {
        let capacity = 2048;
        let mut trail = Trail::new(capacity);
        let offered = 3 * capacity as u64;
        for i in 0..offered {
            trail.push(i as f64, 0.0, 0.0);
        }
        assert!(
            trail.len() <= capacity && trail.len() > capacity / 2,
            "{}",
            trail.len()
        );
        let xs: Vec<f64> = trail.points().iter().map(|p| p.0).collect();
        assert_eq!(xs[0], 0.0);
        assert!(
            xs.windows(2).all(|w| w[1] - w[0] == 4.0),
            "an even stride after two halvings"
        );
        assert!(
            offered as f64 - 1.0 - xs[xs.len() - 1] < 4.0,
            "the newest point is near the end"
        );
        assert_eq!(trail.offered(), offered);
    }
}
