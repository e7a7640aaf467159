//! The figure-of-eight reference of eq (37), generated recursively one time step ahead.
//!
//! Sample k carries the reference pose at t = kT and the velocities (v_r,k, w_r,k) that carry it
//! to sample k+1: θ_r,k is the heading of the chord from position k to k+1 (four-quadrant,
//! unwrapped), v_r,k its length over T, and w_r,k the turn to the next chord over T. So the
//! reference is itself an exact trajectory of the Euler unicycle.

use crate::config::ReferenceConfig;
use crate::paper::robot::{Pose, wrap_angle};

#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReferenceSample {
    pub tick: u64,
    pub pose: Pose,
    pub v: f64,
    pub w: f64,
}

/// Generates reference samples in tick order.
#[derive(Debug, Clone)]
pub struct ReferenceGenerator {
    shape: ReferenceConfig,
    period: f64,
    next_tick: u64,
    /// Unwrapped heading of the chord leaving the next sample.
    heading: f64,
}

impl ReferenceGenerator {
    pub fn new(shape: &ReferenceConfig, period: f64) -> Self {
        let mut generator = ReferenceGenerator {
            shape: shape.clone(),
            period,
            next_tick: 0,
            heading: 0.0,
        };
        generator.heading = generator.chord_heading(0);
        generator
    }

    /// A generator whose next sample is `tick` (replays the heading unwrapping up to it).
    pub fn starting_at(shape: &ReferenceConfig, period: f64, tick: u64) -> Self {
        let mut generator = Self::new(shape, period);
        for _ in 0..tick {
            generator.next_sample();
        }
        generator
    }

    /// Tick of the sample [`Self::next_sample`] returns next.
    pub fn next_tick(&self) -> u64 {
        self.next_tick
    }

    /// Position on the figure of eight at time t, eq (37).
    pub fn position(&self, t: f64) -> (f64, f64) {
        let s = &self.shape;
        (
            s.amplitude_x_m * (s.omega_x_rad_s * t).cos(),
            s.amplitude_y_m * (s.omega_y_rad_s * t).sin(),
        )
    }

    fn position_at_tick(&self, tick: u64) -> (f64, f64) {
        self.position(tick as f64 * self.period)
    }

    fn chord(&self, tick: u64) -> (f64, f64) {
        let (x0, y0) = self.position_at_tick(tick);
        let (x1, y1) = self.position_at_tick(tick + 1);
        (x1 - x0, y1 - y0)
    }

    fn chord_heading(&self, tick: u64) -> f64 {
        let (dx, dy) = self.chord(tick);
        dy.atan2(dx)
    }

    /// The next sample, k = 0, 1, 2, ...
    pub fn next_sample(&mut self) -> ReferenceSample {
        let k = self.next_tick;
        let (x, y) = self.position_at_tick(k);
        let (dx, dy) = self.chord(k);
        let turn = wrap_angle(self.chord_heading(k + 1) - self.heading);
        let sample = ReferenceSample {
            tick: k,
            pose: Pose {
                x,
                y,
                theta: self.heading,
            },
            v: dx.hypot(dy) / self.period,
            w: turn / self.period,
        };
        self.heading += turn;
        self.next_tick += 1;
        sample
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper_shape() -> ReferenceConfig {
        ReferenceConfig {
            amplitude_x_m: 2.0,
            omega_x_rad_s: 0.25,
            amplitude_y_m: 2.0,
            omega_y_rad_s: 0.5,
            horizon_ticks: crate::config::DEFAULT_HORIZON_TICKS,
        }
    }

    #[test]
    fn reference_is_an_exact_euler_unicycle_trajectory() {
        let period = 0.01;
        let mut generator = ReferenceGenerator::new(&paper_shape(), period);
        let mut previous = generator.next_sample();
        for _ in 0..2600 {
            let next = generator.next_sample();
            let p = previous.pose;
            assert!((p.x + period * previous.v * p.theta.cos() - next.pose.x).abs() < 1e-12);
            assert!((p.y + period * previous.v * p.theta.sin() - next.pose.y).abs() < 1e-12);
            assert!((p.theta + period * previous.w - next.pose.theta).abs() < 1e-12);
            previous = next;
        }
    }

    #[test]
    fn heading_is_unwrapped_and_speed_stays_in_the_expected_band() {
        let mut generator = ReferenceGenerator::new(&paper_shape(), 0.01);
        let samples: Vec<_> = (0..2500).map(|_| generator.next_sample()).collect();
        let (vmin, vmax) = samples.iter().fold((f64::MAX, f64::MIN), |(lo, hi), s| {
            (lo.min(s.v), hi.max(s.v))
        });
        assert!(vmin > 0.34 && vmax < 1.13, "v_r in [{vmin}, {vmax}]");
        // Start: moving along +y (x' = 0, y' = 1), heading about π/2.
        assert!((samples[0].pose.theta - std::f64::consts::FRAC_PI_2).abs() < 0.01);
        for pair in samples.windows(2) {
            assert!(
                (pair[1].pose.theta - pair[0].pose.theta).abs() < 0.05,
                "heading jumps at {}",
                pair[1].tick
            );
        }
    }

    #[test]
    fn starting_at_gives_the_same_samples_as_running_up_to_it() {
        let mut full = ReferenceGenerator::new(&paper_shape(), 0.01);
        let expected: Vec<_> = (0..1300).map(|_| full.next_sample()).collect();
        let mut late = ReferenceGenerator::starting_at(&paper_shape(), 0.01, 1257);
        assert_eq!(late.next_sample(), expected[1257]);
    }
}
