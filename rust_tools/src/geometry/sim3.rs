//! Similarity transforms `T = (s, R, t)` acting as `x' = s R x + t` (paper eq. sim3_action_app).
//!
//! Frames follow Habitat: world y up, camera looking along -z. A transform named
//! `T_a_to_b` maps coordinates expressed in frame `a` into frame `b`.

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
    fn rejects_bad_scale() {
        assert!(Sim3::from_params(0.0, [0.0, 0.0, 0.0, 1.0], [0.0; 3]).is_err());
        assert!(Sim3::from_params(f64::NAN, [0.0, 0.0, 0.0, 1.0], [0.0; 3]).is_err());
    }
}
