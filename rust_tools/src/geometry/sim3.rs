//! Similarity transforms `T = (s, R, t)` acting as `x' = s R x + t` (paper eq. sim3_action_app).
//!
//! Frames follow Habitat: world y up, camera looking along -z. A transform named
//! `T_a_to_b` maps coordinates expressed in frame `a` into frame `b` (the paper's
//! `T_a^b`). SE(3) is the subgroup with unit scale ([`Sim3::rigid`]); the fixed camera-to-body
//! extrinsic is one ([`camera_to_world`], paper eq. camera_pose_app).
//!
//! The Lie algebra sim(3) is parametrised by the 7-vector `xi = [omega, upsilon, sigma]`:
//! `omega` (3) the rotation vector (axis times angle, radians), `upsilon` (3) the translational
//! part, `sigma` the log-scale. [`Sim3::exp`] maps it to `s = e^sigma`, `R = exp(omega^)`,
//! `t = W(omega, sigma) upsilon` with `W = int_0^1 e^(sigma tau) exp(tau omega^) d tau`;
//! for `sigma = 0` this is the SE(3) exponential and `(omega, upsilon)` the se(3) twist.

use nalgebra::{Matrix3, Matrix4, Quaternion, Rotation3, UnitQuaternion, Vector3};

use crate::error::{ensure_finite, ToolError, ToolResult};

/// A similarity transform with scale `s > 0`, rotation `R` in SO(3) and translation `t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sim3 {
    /// Scale factor `s > 0` (1 for a rigid SE(3) transform).
    pub scale: f64,
    /// Rotation `R`.
    pub rotation: Rotation3<f64>,
    /// Translation `t`, expressed in the target frame.
    pub translation: Vector3<f64>,
}

impl Default for Sim3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Sim3 {
    /// A rigid SE(3) transform (unit scale).
    pub fn rigid(rotation: Rotation3<f64>, translation: Vector3<f64>) -> ToolResult<Self> {
        Self::new(1.0, rotation, translation)
    }

    /// Whether the scale is 1 within `tol` (the transform is in SE(3)).
    pub fn is_rigid(&self, tol: f64) -> bool {
        (self.scale - 1.0).abs() <= tol
    }

    /// The identity transform.
    pub fn identity() -> Self {
        Self { scale: 1.0, rotation: Rotation3::identity(), translation: Vector3::zeros() }
    }

    /// Builds a transform, checking `scale > 0` and finiteness.
    pub fn new(scale: f64, rotation: Rotation3<f64>, translation: Vector3<f64>) -> ToolResult<Self> {
        if !(scale.is_finite() && scale > 0.0) {
            return Err(ToolError::value(format!("Sim3 scale must be finite and > 0, got {scale}")));
        }
        ensure_finite("Sim3 translation", translation.iter().copied())?;
        ensure_finite("Sim3 rotation", rotation.matrix().iter().copied())?;
        Ok(Self { scale, rotation, translation })
    }

    /// Builds a transform from `(s, [qx, qy, qz, qw], t)`; the quaternion is normalised.
    pub fn from_params(scale: f64, quat_xyzw: [f64; 4], translation: [f64; 3]) -> ToolResult<Self> {
        ensure_finite("quaternion", quat_xyzw)?;
        let [x, y, z, w] = quat_xyzw;
        let norm = (x * x + y * y + z * z + w * w).sqrt();
        if norm < 1e-12 {
            return Err(ToolError::value("quaternion has zero norm"));
        }
        let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
        Self::new(scale, q.to_rotation_matrix(), Vector3::from(translation))
    }

    /// Returns `(s, [qx, qy, qz, qw], t)` with `qw >= 0`.
    pub fn to_params(&self) -> (f64, [f64; 4], [f64; 3]) {
        let q = UnitQuaternion::from_rotation_matrix(&self.rotation);
        let c = q.coords; // nalgebra stores [i, j, k, w]
        let sign = if c[3] < 0.0 { -1.0 } else { 1.0 };
        (
            self.scale,
            [sign * c[0], sign * c[1], sign * c[2], sign * c[3]],
            [self.translation.x, self.translation.y, self.translation.z],
        )
    }

    /// Homogeneous 4x4 matrix `[[sR, t], [0, 1]]`.
    pub fn matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        let sr = self.rotation.matrix() * self.scale;
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&sr);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }

    /// Parses a homogeneous 4x4 matrix `[[sR, t], [0, 1]]`. The upper-left block must be a
    /// positive multiple of a rotation within `tol` (relative); the last row must be `[0,0,0,1]`.
    pub fn from_matrix(m: &Matrix4<f64>, tol: f64) -> ToolResult<Self> {
        ensure_finite("matrix", m.iter().copied())?;
        let bottom = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
        if bottom.iter().zip([0.0, 0.0, 0.0, 1.0]).any(|(a, b)| (a - b).abs() > tol) {
            return Err(ToolError::value(format!("last row must be [0, 0, 0, 1], got {bottom:?}")));
        }
        let sr: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let det = sr.determinant();
        if det <= 0.0 {
            return Err(ToolError::value(format!("sR block has non-positive determinant {det}")));
        }
        let scale = det.cbrt();
        let r = sr / scale;
        let ortho_err = (r.transpose() * r - Matrix3::identity()).abs().max();
        if ortho_err > tol {
            return Err(ToolError::value(format!(
                "sR block is not a scaled rotation (orthogonality error {ortho_err:.3e})"
            )));
        }
        let rotation = Rotation3::from_matrix_unchecked(r).renormalize_ok();
        Self::new(scale, rotation, m.fixed_view::<3, 1>(0, 3).into_owned())
    }

    /// Applies the transform to one point: `s R x + t`.
    #[inline]
    pub fn apply(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * x * self.scale + self.translation
    }

    /// Composition `self ∘ other` (apply `other` first).
    pub fn compose(&self, other: &Sim3) -> Sim3 {
        Sim3 {
            scale: self.scale * other.scale,
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation * self.scale + self.translation,
        }
    }

    /// Inverse transform: `x = (1/s) R^T (x' - t)`.
    pub fn inverse(&self) -> Sim3 {
        let rinv = self.rotation.inverse();
        let sinv = 1.0 / self.scale;
        Sim3 { scale: sinv, rotation: rinv, translation: -(rinv * self.translation) * sinv }
    }

    /// The logarithm `[omega, upsilon, sigma]` (see the module docs); `|omega| <= pi`.
    pub fn log(&self) -> [f64; 7] {
        let omega = UnitQuaternion::from_rotation_matrix(&self.rotation).scaled_axis();
        let sigma = self.scale.ln();
        let w = sim3_w(&omega, sigma);
        // W's eigenvalues are 1-ish along omega and (e^(sigma + i theta) - 1) / (sigma + i theta)
        // across it: never zero for theta <= pi, so the solve always succeeds
        let upsilon = w.lu().solve(&self.translation).unwrap_or_else(Vector3::zeros);
        [omega.x, omega.y, omega.z, upsilon.x, upsilon.y, upsilon.z, sigma]
    }

    /// The exponential of `xi = [omega, upsilon, sigma]` (see the module docs).
    pub fn exp(xi: [f64; 7]) -> ToolResult<Self> {
        ensure_finite("sim(3) vector", xi)?;
        if xi[6].abs() > 700.0 {
            return Err(ToolError::value(format!("log-scale {} overflows", xi[6])));
        }
        let omega = Vector3::new(xi[0], xi[1], xi[2]);
        let upsilon = Vector3::new(xi[3], xi[4], xi[5]);
        let w = sim3_w(&omega, xi[6]);
        Self::new(xi[6].exp(), Rotation3::new(omega), w * upsilon)
    }
}

/// `J_k(sigma) = int_0^1 e^(sigma tau) tau^k d tau` for `k = 0..=8`.
fn exp_moments(sigma: f64) -> [f64; 9] {
    let mut j = [0.0; 9];
    if sigma.abs() < 2.0 {
        // entire series sum_m sigma^m / (m! (m + k + 1)); 40 terms reach 1e-18 for |sigma| < 2
        let mut term = 1.0;
        for m in 0..40 {
            for (k, jk) in j.iter_mut().enumerate() {
                *jk += term / (m + k + 1) as f64;
            }
            term *= sigma / (m + 1) as f64;
            if term.abs() < 1e-20 {
                break;
            }
        }
    } else {
        // forward recurrence J_k = (e^sigma - k J_(k-1)) / sigma, stable for |sigma| >= 2
        let e = sigma.exp();
        j[0] = sigma.exp_m1() / sigma;
        for k in 1..9 {
            j[k] = (e - k as f64 * j[k - 1]) / sigma;
        }
    }
    j
}

/// `W(omega, sigma) = a I + b [omega]_x + c [omega]_x^2`, the translation Jacobian of exp.
fn sim3_w(omega: &Vector3<f64>, sigma: f64) -> Matrix3<f64> {
    let theta = omega.norm();
    let th2 = theta * theta;
    let j = exp_moments(sigma);
    let (a, b, c) = if theta < 0.05 {
        // Taylor in theta of sin(theta tau)/theta and (1 - cos(theta tau))/theta^2
        let th4 = th2 * th2;
        let th6 = th4 * th2;
        (
            j[0],
            j[1] - th2 * j[3] / 6.0 + th4 * j[5] / 120.0 - th6 * j[7] / 5040.0,
            j[2] / 2.0 - th2 * j[4] / 24.0 + th4 * j[6] / 720.0 - th6 * j[8] / 40320.0,
        )
    } else {
        let e = sigma.exp();
        let den = sigma * sigma + th2;
        let (sn, cs) = theta.sin_cos();
        let int_sin = (e * (sigma * sn - theta * cs) + theta) / den;
        let int_cos = (e * (sigma * cs + theta * sn) - sigma) / den;
        (j[0], int_sin / theta, (j[0] - int_cos) / th2)
    };
    let k = omega.cross_matrix();
    Matrix3::identity() * a + k * b + k * k * c
}

/// The camera pose in the world, `T_cam_to_world = T_body_to_world ∘ T_cam_to_body`
/// (paper eq. camera_pose_app); `T_cam_to_body` is the rigid extrinsic.
pub fn camera_to_world(t_body_to_world: &Sim3, t_cam_to_body: &Sim3) -> Sim3 {
    t_body_to_world.compose(t_cam_to_body)
}

/// The relative pose `T_prev_cam_to_cur_cam = (T_cur_cam_to_world)^-1 ∘ T_prev_cam_to_world`
/// (paper eq. relative_sim3_app): maps points of the previous camera frame into the current one.
pub fn relative_camera_pose(t_prev_cam_to_world: &Sim3, t_cur_cam_to_world: &Sim3) -> Sim3 {
    t_cur_cam_to_world.inverse().compose(t_prev_cam_to_world)
}

trait RenormalizeOk {
    fn renormalize_ok(self) -> Self;
}

impl RenormalizeOk for Rotation3<f64> {
    /// Projects a nearly orthogonal matrix onto SO(3) through its quaternion.
    fn renormalize_ok(self) -> Self {
        UnitQuaternion::from_rotation_matrix(&self).to_rotation_matrix()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Sim3 {
        Sim3::from_params(1.7, [0.1, -0.4, 0.3, 0.8], [0.5, -2.0, 3.0]).unwrap()
    }

    #[test]
    fn inverse_composes_to_identity() {
        let t = sample();
        let id = t.compose(&t.inverse());
        assert!((id.scale - 1.0).abs() < 1e-12);
        assert!((id.rotation.matrix() - Matrix3::identity()).abs().max() < 1e-12);
        assert!(id.translation.norm() < 1e-12);
    }

    #[test]
    fn matrix_round_trip() {
        let t = sample();
        let back = Sim3::from_matrix(&t.matrix(), 1e-9).unwrap();
        assert!((back.matrix() - t.matrix()).abs().max() < 1e-12);
        let (s, q, tr) = t.to_params();
        let again = Sim3::from_params(s, q, tr).unwrap();
        assert!((again.matrix() - t.matrix()).abs().max() < 1e-12);
    }

    #[test]
    fn log_of_identity_is_zero_and_exp_of_zero_is_identity() {
        assert!(Sim3::identity().log().iter().all(|v| v.abs() < 1e-15));
        let id = Sim3::exp([0.0; 7]).unwrap();
        assert!((id.matrix() - Matrix4::identity()).abs().max() < 1e-15);
    }

    #[test]
    fn exp_matches_numerical_integration_of_w() {
        // W = int_0^1 e^(sigma tau) R(tau omega) d tau by the midpoint rule
        for (omega, sigma) in [
            (Vector3::new(0.3, -1.2, 0.8), 0.4),
            (Vector3::new(0.01, 0.02, -0.01), -0.7),
            (Vector3::new(2.0, 0.5, 1.0), 3.0),
            (Vector3::new(0.0, 1e-7, 0.0), 1e-9),
        ] {
            let n = 20_000;
            let mut w = Matrix3::zeros();
            for i in 0..n {
                let tau = (i as f64 + 0.5) / n as f64;
                w += Rotation3::new(omega * tau).matrix() * (sigma * tau).exp() / n as f64;
            }
            let ups = Vector3::new(0.5, -1.0, 2.0);
            let xi = [omega.x, omega.y, omega.z, ups.x, ups.y, ups.z, sigma];
            let t = Sim3::exp(xi).unwrap();
            assert!((t.translation - w * ups).norm() < 1e-7, "{omega:?} {sigma}");
            assert!((t.scale - sigma.exp()).abs() < 1e-15);
        }
    }

    #[test]
    fn rigid_exp_is_se3_exp() {
        // for sigma = 0 and a rotation about y: t = V upsilon with the textbook SE(3) V
        let theta: f64 = 0.9;
        let omega = Vector3::new(0.0, theta, 0.0);
        let k = omega.cross_matrix();
        let v = Matrix3::identity()
            + k * ((1.0 - theta.cos()) / (theta * theta))
            + k * k * ((theta - theta.sin()) / (theta * theta * theta));
        let ups = Vector3::new(1.0, 2.0, 3.0);
        let t = Sim3::exp([0.0, theta, 0.0, 1.0, 2.0, 3.0, 0.0]).unwrap();
        assert!(t.is_rigid(1e-15));
        assert!((t.translation - v * ups).norm() < 1e-13);
    }

    proptest::proptest! {
        #[test]
        fn log_exp_round_trip(
            axis in proptest::array::uniform3(-1.0f64..1.0),
            angle in 0.0f64..3.1,
            ups in proptest::array::uniform3(-5.0f64..5.0),
            sigma in -3.0f64..3.0,
        ) {
            let a = Vector3::from(axis);
            proptest::prop_assume!(a.norm() > 1e-3);
            let omega = a.normalize() * angle;
            let xi = [omega.x, omega.y, omega.z, ups[0], ups[1], ups[2], sigma];
            let t = Sim3::exp(xi).unwrap();
            let back = t.log();
            for k in 0..7 {
                proptest::prop_assert!((back[k] - xi[k]).abs() < 1e-9 * (1.0 + xi[k].abs()), "{k}: {back:?} vs {xi:?}");
            }
            let again = Sim3::exp(back).unwrap();
            proptest::prop_assert!((again.matrix() - t.matrix()).abs().max() < 1e-9 * (1.0 + t.matrix().abs().max()));
        }
    }

    #[test]
    fn camera_conventions_compose_as_the_paper_says() {
        let body_to_world = Sim3::from_params(1.3, [0.0, 0.3, 0.0, 0.95], [2.0, 0.0, -1.0]).unwrap();
        let cam_to_body = Sim3::rigid(Rotation3::identity(), Vector3::new(0.0, 1.25, 0.0)).unwrap();
        let cam_to_world = camera_to_world(&body_to_world, &cam_to_body);
        let x_cam = Vector3::new(0.1, -0.2, -3.0);
        let expect = body_to_world.apply(&cam_to_body.apply(&x_cam));
        assert!((cam_to_world.apply(&x_cam) - expect).norm() < 1e-12);
        // a point seen by the previous camera lands where the current camera sees it
        let prev = cam_to_world;
        let cur = Sim3::from_params(1.25, [0.1, 0.2, 0.0, 0.97], [2.2, 1.2, -1.4]).unwrap();
        let rel = relative_camera_pose(&prev, &cur);
        let x_world = prev.apply(&x_cam);
        assert!((rel.apply(&x_cam) - cur.inverse().apply(&x_world)).norm() < 1e-12);
    }

    #[test]
    fn rejects_bad_scale() {
        assert!(Sim3::from_params(0.0, [0.0, 0.0, 0.0, 1.0], [0.0; 3]).is_err());
        assert!(Sim3::from_params(f64::NAN, [0.0, 0.0, 0.0, 1.0], [0.0; 3]).is_err());
    }
}
