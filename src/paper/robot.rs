//! Unicycle kinematics and the discrete trajectory-error model of the paper (eqs 1-7).

use nalgebra::{Matrix3x2, Vector2, Vector3};

/// Pose q = [x y θ]ᵀ of the axle midpoint in the fixed frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

/// Velocity command u = [v w]ᵀ (linear m/s, angular rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    pub v: f64,
    pub w: f64,
}

impl Command {
    pub fn as_vector(self) -> Vector2<f64> {
        Vector2::new(self.v, self.w)
    }
}

/// Wraps an angle to (−π, π].
/// The heading θ as the rotation about z, a unit quaternion [x, y, z, w] = [0, 0, sin θ/2,
/// cos θ/2] (how the viewers' messages carry a pose in the plane).
pub fn heading_quaternion(theta: f64) -> [f64; 4] {
    let half = theta / 2.0;
    [0.0, 0.0, half.sin(), half.cos()]
}

pub fn wrap_angle(angle: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let wrapped = angle - TAU * (angle / TAU).round();
    if wrapped <= -PI {
        wrapped + TAU
    } else {
        wrapped
    }
}

/// Tracking error, eq (2): e = Rot(θ)·(q_r − q), with e3 wrapped to (−π, π].
pub fn tracking_error(pose: &Pose, reference: &Pose) -> Vector3<f64> {
    let (dx, dy) = (reference.x - pose.x, reference.y - pose.y);
    let (sin, cos) = pose.theta.sin_cos();
    Vector3::new(
        cos * dx + sin * dy,
        -sin * dx + cos * dy,
        wrap_angle(reference.theta - pose.theta),
    )
}

/// The robot's true discrete error functions f_{k−1} (eq 5) and G_{k−1} (eq 6) for sampling
/// interval `period` and reference velocities (v_r, w_r): e_k = f + G u (eq 4).
pub fn error_model(
    e: &Vector3<f64>,
    v_r: f64,
    w_r: f64,
    period: f64,
) -> (Vector3<f64>, Matrix3x2<f64>) {
    let f = Vector3::new(
        e.x + period * v_r * e.z.cos(),
        e.y + period * v_r * e.z.sin(),
        e.z + period * w_r,
    );
    #[rustfmt::skip]
    let g = Matrix3x2::new(
        -period, period * e.y,
        0.0,     -period * e.x,
        0.0,     -period,
    );
    (f, g)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn wrap_angle_lands_in_the_half_open_interval() {
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-15);
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5 + 4.0 * PI) - 0.5).abs() < 1e-12);
        assert!((wrap_angle(-0.5 - 6.0 * PI) + 0.5).abs() < 1e-12);
    }

    #[test]
    fn tracking_error_is_expressed_in_the_robot_frame() {
        // Robot at the origin facing +y; reference 1 m ahead of it, same heading.
        let robot = Pose {
            x: 0.0,
            y: 0.0,
            theta: PI / 2.0,
        };
        let reference = Pose {
            x: 0.0,
            y: 1.0,
            theta: PI / 2.0,
        };
        let e = tracking_error(&robot, &reference);
        assert!((e.x - 1.0).abs() < 1e-12 && e.y.abs() < 1e-12 && e.z.abs() < 1e-12);
        // Reference 1 m to the robot's left.
        let left = Pose {
            x: -1.0,
            y: 0.0,
            theta: PI / 2.0,
        };
        let e = tracking_error(&robot, &left);
        assert!(e.x.abs() < 1e-12 && (e.y - 1.0).abs() < 1e-12);
    }

    #[test]
    fn error_model_matches_one_euler_step_of_robot_and_reference() {
        // Small step: the discrete model (4) must agree with moving both unicycles by Euler.
        let period = 1e-4;
        let robot = Pose {
            x: 0.3,
            y: -0.2,
            theta: 0.4,
        };
        let reference = Pose {
            x: 0.5,
            y: 0.1,
            theta: 0.9,
        };
        let (v_r, w_r, v, w) = (0.8, 0.3, 0.6, -0.2);
        let e = tracking_error(&robot, &reference);
        let (f, g) = error_model(&e, v_r, w_r, period);
        let predicted = f + g * Vector2::new(v, w);
        let step = |p: &Pose, v: f64, w: f64| Pose {
            x: p.x + period * v * p.theta.cos(),
            y: p.y + period * v * p.theta.sin(),
            theta: p.theta + period * w,
        };
        let actual = tracking_error(&step(&robot, v, w), &step(&reference, v_r, w_r));
        // The Euler discretisation is first order: the difference is O(T²).
        assert!(
            (predicted - actual).amax() < 10.0 * period * period,
            "{predicted} vs {actual}"
        );
    }
}
