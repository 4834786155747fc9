//! Pinhole camera: back-projection of depth (paper eq. pixel_camera_point_app), projection and
//! reprojection of one view into another (the validity mask `M_rep` of eq. image_value_temporal).
//!
//! Conventions (Habitat, and the project's MuJoCo renderer, both OpenGL rasterisers):
//! - pixel `(u, v)` is column `u`, row `v`, row 0 at the top; integer coordinates are pixel
//!   centres, i.e. pixel `u` covers `[u - 0.5, u + 0.5)`. In the "corner at 0" convention of
//!   OpenGL this is the centre `u + 0.5` of the cell `[u, u + 1)`; both give `cx = (W - 1) / 2`.
//! - `fx = fy = 0.5 W / tan(hfov / 2)` (square pixels; the vertical FOV follows from `H`).
//! - `K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]` maps rays of the OpenCV camera frame (x right,
//!   y down, z forward) to pixels. The camera frame used everywhere else is Habitat's: x right,
//!   y up, looking along -z, so `x_cam = Z diag(1, -1, -1) K^-1 [u, v, 1]^T`: a pixel below the
//!   image centre has negative y, and every visible point has negative z.
//! - depth `Z` is the distance along the optical axis (`Z = -z`), not the ray length; a depth
//!   that is NaN, infinite or `<= 0` marks an invalid pixel.

use nalgebra::{Matrix3, Vector3};
use ndarray::{Array2, Array3, ArrayView2, ArrayView3};

use crate::error::{ToolError, ToolResult};
use crate::geometry::Sim3;

/// An ideal pinhole camera with square pixels and the principal point at the image centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeCamera {
    /// Image width `W` in pixels.
    pub width: usize,
    /// Image height `H` in pixels.
    pub height: usize,
    /// Focal length in pixels, horizontal.
    pub fx: f64,
    /// Focal length in pixels, vertical.
    pub fy: f64,
    /// Principal point column, `(W - 1) / 2`.
    pub cx: f64,
    /// Principal point row, `(H - 1) / 2`.
    pub cy: f64,
}

/// Whether a depth value marks a valid pixel.
#[inline]
pub fn depth_is_valid(z: f32) -> bool {
    z.is_finite() && z > 0.0
}

impl PinholeCamera {
    /// A camera from its horizontal field of view (degrees, in (0, 180)) and image size.
    pub fn from_hfov(hfov_deg: f64, width: usize, height: usize) -> ToolResult<Self> {
        if !(hfov_deg.is_finite() && hfov_deg > 0.0 && hfov_deg < 180.0) {
            return Err(ToolError::value(format!("hfov_deg must be in (0, 180), got {hfov_deg}")));
        }
        if width == 0 || height == 0 {
            return Err(ToolError::value(format!("image size must be positive, got {width}x{height}")));
        }
        let f = 0.5 * width as f64 / (0.5 * hfov_deg.to_radians()).tan();
        Ok(Self {
            width,
            height,
            fx: f,
            fy: f,
            cx: (width as f64 - 1.0) / 2.0,
            cy: (height as f64 - 1.0) / 2.0,
        })
    }

    /// Horizontal field of view in degrees.
    pub fn hfov_deg(&self) -> f64 {
        (2.0 * (0.5 * self.width as f64 / self.fx).atan()).to_degrees()
    }

    /// The intrinsic matrix `K`.
    pub fn k(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Camera-frame point (Habitat axes) of pixel `(u, v)` at depth `z` along the optical axis.
    #[inline]
    pub fn backproject_pixel(&self, u: f64, v: f64, z: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) / self.fx * z, -(v - self.cy) / self.fy * z, -z)
    }

    /// `(u, v, Z)` of a camera-frame point, `Z = -z`; `None` unless `Z > 0`.
    #[inline]
    pub fn project_point(&self, p: &Vector3<f64>) -> Option<(f64, f64, f64)> {
        let z = -p.z;
        if z.is_nan() || z <= 0.0 {
            return None;
        }
        Some((self.fx * p.x / z + self.cx, -self.fy * p.y / z + self.cy, z))
    }

    /// The pixel `(row, col)` whose area contains `(u, v)`, if it is inside the image.
    #[inline]
    pub fn pixel_at(&self, u: f64, v: f64) -> Option<(usize, usize)> {
        let (c, r) = ((u + 0.5).floor(), (v + 0.5).floor());
        if c >= 0.0 && r >= 0.0 && c < self.width as f64 && r < self.height as f64 {
            Some((r as usize, c as usize))
        } else {
            None
        }
    }

    fn check_image(&self, name: &str, shape: &[usize]) -> ToolResult<()> {
        if shape[0] != self.height || shape[1] != self.width {
            return Err(ToolError::shape(format!(
                "{name} must be ({}, {}) for this camera, got {:?}",
                self.height, self.width, shape
            )));
        }
        Ok(())
    }

    /// Back-projects a whole depth image `(H, W)`: points `(H, W, 3)` in the camera frame, or
    /// in the frame `T_cam_to_x` maps to (eq. pixel_to_world_app) when given, NaN at invalid
    /// pixels, and the validity mask `(H, W)`.
    pub fn backproject_depth(
        &self,
        depth: &ArrayView2<'_, f32>,
        t_cam_to_x: Option<&Sim3>,
    ) -> ToolResult<(Array3<f64>, Array2<bool>)> {
        self.check_image("depth", depth.shape())?;
        let (h, w) = (self.height, self.width);
        let mut pts = Array3::<f64>::from_elem((h, w, 3), f64::NAN);
        let mut valid = Array2::<bool>::from_elem((h, w), false);
        let m = t_cam_to_x.map(|t| t.rotation.matrix() * t.scale);
        let t = t_cam_to_x.map(|t| t.translation);
        for r in 0..h {
            for c in 0..w {
                let z = depth[[r, c]];
                if !depth_is_valid(z) {
                    continue;
                }
                let mut p = self.backproject_pixel(c as f64, r as f64, f64::from(z));
                if let (Some(m), Some(t)) = (&m, &t) {
                    p = m * p + t;
                }
                pts[[r, c, 0]] = p.x;
                pts[[r, c, 1]] = p.y;
                pts[[r, c, 2]] = p.z;
                valid[[r, c]] = true;
            }
        }
        Ok((pts, valid))
    }
}

/// One view's depth (and optional values) carried into another view of the same camera.
#[derive(Debug, Clone, PartialEq)]
pub struct Reprojection {
    /// `(H, W)` depth along the destination optical axis of the nearest source sample landing
    /// in each destination pixel (z-buffered), NaN where none lands.
    pub depth: Array2<f32>,
    /// `(H, W)` the paper's `M_rep`: a sample landed, with positive depth, inside the image,
    /// and agrees with the destination depth: `|Z_rep - Z_dst| <= rel_tol * Z_dst`.
    pub valid: Array2<bool>,
    /// `(H, W, C)` source values carried along, 0 where `valid` is false.
    pub values: Option<Array3<f32>>,
}

/// Forward-warps the source view into the destination view: every valid source pixel is
/// back-projected with `depth_src`, mapped by `T_src_cam_to_dst_cam` (eq. relative_sim3_app),
/// projected, and splatted into its nearest destination pixel keeping the closest sample.
/// Holes remain where the destination sees surfaces the source did not (or magnifies them).
pub fn reproject(
    camera: &PinholeCamera,
    depth_src: &ArrayView2<'_, f32>,
    t_src_cam_to_dst_cam: &Sim3,
    depth_dst: &ArrayView2<'_, f32>,
    values_src: Option<&ArrayView3<'_, f32>>,
    rel_tol: f64,
) -> ToolResult<Reprojection> {
    camera.check_image("depth_src", depth_src.shape())?;
    camera.check_image("depth_dst", depth_dst.shape())?;
    if let Some(v) = values_src {
        camera.check_image("values", &v.shape()[..2])?;
    }
    if !(rel_tol.is_finite() && rel_tol >= 0.0) {
        return Err(ToolError::value(format!("rel_tol must be finite and >= 0, got {rel_tol}")));
    }
    let (h, w) = (camera.height, camera.width);
    let m = t_src_cam_to_dst_cam.rotation.matrix() * t_src_cam_to_dst_cam.scale;
    let t = t_src_cam_to_dst_cam.translation;
    // p_dst = Z (a_c M e0 + b_r M e1 - M e2) + t with a_c = (c - cx) / fx, b_r = -(r - cy) / fy
    let (m0, m1, m2) = (m.column(0).into_owned(), m.column(1).into_owned(), m.column(2).into_owned());
    let col_dirs: Vec<Vector3<f64>> = (0..w).map(|c| m0 * ((c as f64 - camera.cx) / camera.fx)).collect();
    let mut zbuf = vec![f64::INFINITY; h * w];
    let mut from = vec![usize::MAX; h * w];
    let (wf, hf) = (w as f64, h as f64);
    for (r, row) in depth_src.outer_iter().enumerate() {
        let row_dir = m1 * (-(r as f64 - camera.cy) / camera.fy) - m2;
        for (c, &z) in row.iter().enumerate() {
            if !depth_is_valid(z) {
                continue;
            }
            let p = (col_dirs[c] + row_dir) * f64::from(z) + t;
            let zd = -p.z;
            if zd.is_nan() || zd <= 0.0 {
                continue;
            }
            let inv = 1.0 / zd;
            let cc = (camera.fx * p.x * inv + camera.cx + 0.5).floor();
            let rr = (-camera.fy * p.y * inv + camera.cy + 0.5).floor();
            if !(cc >= 0.0 && rr >= 0.0 && cc < wf && rr < hf) {
                continue;
            }
            let k = rr as usize * w + cc as usize;
            if zd < zbuf[k] {
                zbuf[k] = zd;
                from[k] = r * w + c;
            }
        }
    }
    let channels = values_src.map_or(0, |v| v.shape()[2]);
    let mut depth = Array2::<f32>::from_elem((h, w), f32::NAN);
    let mut valid = Array2::<bool>::from_elem((h, w), false);
    let mut values = values_src.map(|_| Array3::<f32>::zeros((h, w, channels)));
    for r in 0..h {
        for c in 0..w {
            let k = from[r * w + c];
            if k == usize::MAX {
                continue;
            }
            let zr = zbuf[r * w + c];
            depth[[r, c]] = zr as f32;
            let zd = depth_dst[[r, c]];
            if !(depth_is_valid(zd) && (zr - f64::from(zd)).abs() <= rel_tol * f64::from(zd)) {
                continue;
            }
            valid[[r, c]] = true;
            if let (Some(out), Some(src)) = (values.as_mut(), values_src) {
                let (sr, sc) = (k / w, k % w);
                for ch in 0..channels {
                    out[[r, c, ch]] = src[[sr, sc, ch]];
                }
            }
        }
    }
    Ok(Reprojection { depth, valid, values })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;
    use proptest::prelude::*;

    fn cam() -> PinholeCamera {
        PinholeCamera::from_hfov(90.0, 224, 224).unwrap()
    }

    #[test]
    fn intrinsics_follow_the_documented_conventions() {
        let c = cam();
        assert!((c.fx - 112.0).abs() < 1e-12, "tan(45 deg) = 1 so fx = W / 2");
        assert!((c.cx - 111.5).abs() < 1e-12 && (c.cy - 111.5).abs() < 1e-12);
        assert!((c.hfov_deg() - 90.0).abs() < 1e-12);
        // the right edge of the last pixel column lies on the 45 degree ray
        let p = c.backproject_pixel(223.5, 111.5, 1.0);
        assert!((p.x - 1.0).abs() < 1e-12 && p.y.abs() < 1e-12 && (p.z + 1.0).abs() < 1e-12);
        // a pixel below the centre has negative y
        assert!(c.backproject_pixel(111.5, 200.0, 2.0).y < 0.0);
        assert!(c.backproject_pixel(0.0, 0.0, 2.0).x < 0.0);
        assert_eq!(c.pixel_at(-0.49, 223.49), Some((223, 0)));
        assert_eq!(c.pixel_at(-0.51, 0.0), None);
        assert_eq!(c.pixel_at(0.0, 223.5), None);
    }

    proptest! {
        #[test]
        fn backproject_then_project_is_identity(u in -0.5f64..223.5, v in -0.5f64..223.5, z in 0.05f64..50.0) {
            let c = PinholeCamera::from_hfov(79.0, 224, 160).unwrap();
            let v = v * 160.0 / 224.0;
            let p = c.backproject_pixel(u, v, z);
            let (u2, v2, z2) = c.project_point(&p).unwrap();
            prop_assert!((u2 - u).abs() < 1e-9 && (v2 - v).abs() < 1e-9 && (z2 - z).abs() < 1e-9 * z);
            prop_assert!((p.z + z).abs() < 1e-12, "depth is along the optical axis");
        }
    }

    #[test]
    fn project_rejects_points_behind_the_camera() {
        assert!(cam().project_point(&Vector3::new(0.0, 0.0, 1.0)).is_none());
        assert!(cam().project_point(&Vector3::new(0.0, 0.0, 0.0)).is_none());
    }

    #[test]
    fn backprojected_depth_image_projects_back_to_its_pixels() {
        let c = PinholeCamera::from_hfov(90.0, 8, 6).unwrap();
        let mut depth = Array2::<f32>::from_shape_fn((6, 8), |(r, cc)| 1.0 + 0.1 * (r * 8 + cc) as f32);
        depth[[2, 3]] = f32::NAN;
        depth[[4, 1]] = -1.0;
        depth[[5, 7]] = 0.0;
        let pose = Sim3::from_params(2.0, [0.0, 0.6, 0.0, 0.8], [1.0, 1.25, -3.0]).unwrap();
        let (pts, valid) = c.backproject_depth(&depth.view(), None).unwrap();
        let (world, valid_w) = c.backproject_depth(&depth.view(), Some(&pose)).unwrap();
        assert_eq!(valid, valid_w);
        assert_eq!(valid.iter().filter(|v| !**v).count(), 3);
        assert!(pts[[2, 3, 0]].is_nan() && !valid[[4, 1]]);
        for r in 0..6 {
            for cc in 0..8 {
                if !valid[[r, cc]] {
                    continue;
                }
                let p = Vector3::new(pts[[r, cc, 0]], pts[[r, cc, 1]], pts[[r, cc, 2]]);
                let (u, v, z) = c.project_point(&p).unwrap();
                assert!((u - cc as f64).abs() < 1e-9 && (v - r as f64).abs() < 1e-9);
                assert!((z - f64::from(depth[[r, cc]])).abs() < 1e-6);
                let q = Vector3::new(world[[r, cc, 0]], world[[r, cc, 1]], world[[r, cc, 2]]);
                assert!((q - pose.apply(&p)).norm() < 1e-12);
            }
        }
        let wrong = Array2::<f32>::zeros((8, 6));
        assert!(matches!(c.backproject_depth(&wrong.view(), None), Err(ToolError::Shape(_))));
    }

    /// A room: floor y = -1.25, back wall z = -6 in the world; a camera at the origin.
    fn room_depth(c: &PinholeCamera, cam_to_world: &Sim3) -> Array2<f32> {
        let o = cam_to_world.translation;
        Array2::from_shape_fn((c.height, c.width), |(r, cc)| {
            let d = cam_to_world.rotation * c.backproject_pixel(cc as f64, r as f64, 1.0);
            let mut best = f64::INFINITY;
            if d.y < 0.0 {
                best = best.min((-1.25 - o.y) / d.y);
            }
            if d.z < 0.0 {
                best = best.min((-6.0 - o.z) / d.z);
            }
            if best.is_finite() {
                best as f32
            } else {
                f32::NAN
            }
        })
    }

    #[test]
    fn reprojection_of_a_consistent_scene_is_valid_where_both_views_see_it() {
        let c = PinholeCamera::from_hfov(90.0, 64, 48).unwrap();
        let prev = Sim3::identity();
        let cur =
            Sim3::rigid(Rotation3::from_euler_angles(0.0, 0.2, 0.0), Vector3::new(0.3, 0.0, -0.5)).unwrap();
        let d_prev = room_depth(&c, &prev);
        let d_cur = room_depth(&c, &cur);
        let rel = crate::geometry::sim3::relative_camera_pose(&prev, &cur);
        let values = Array3::from_shape_fn((48, 64, 2), |(r, cc, ch)| (r * 64 + cc) as f32 + ch as f32 * 0.5);
        let rep = reproject(&c, &d_prev.view(), &rel, &d_cur.view(), Some(&values.view()), 0.02).unwrap();
        let n_valid = rep.valid.iter().filter(|v| **v).count();
        assert!(n_valid > 48 * 64 / 2, "most of the view overlaps, got {n_valid}");
        for r in 0..48 {
            for cc in 0..64 {
                if rep.valid[[r, cc]] {
                    let z = f64::from(rep.depth[[r, cc]]);
                    let zc = f64::from(d_cur[[r, cc]]);
                    assert!((z - zc).abs() <= 0.02 * zc);
                    // the carried value names a source pixel whose world point is this pixel's
                    let k = rep.values.as_ref().unwrap()[[r, cc, 0]] as usize;
                    let (sr, sc) = (k / 64, k % 64);
                    let p_src =
                        prev.apply(&c.backproject_pixel(sc as f64, sr as f64, f64::from(d_prev[[sr, sc]])));
                    let p_cur = cur.apply(&c.backproject_pixel(cc as f64, r as f64, zc));
                    assert!((p_src - p_cur).norm() < 0.25, "{p_src:?} vs {p_cur:?}");
                    assert_eq!(rep.values.as_ref().unwrap()[[r, cc, 1]], k as f32 + 0.5);
                }
            }
        }
        // an occluder in the current view (depth far smaller) invalidates the samples behind it
        let mut occluded = d_cur.clone();
        for r in 10..20 {
            for cc in 20..40 {
                occluded[[r, cc]] = 0.5;
            }
        }
        let rep2 = reproject(&c, &d_prev.view(), &rel, &occluded.view(), None, 0.02).unwrap();
        assert!((10..20).all(|r| (20..40).all(|cc| !rep2.valid[[r, cc]])));
        assert!(rep2.values.is_none());
    }

    #[test]
    fn reprojection_with_identity_keeps_every_valid_pixel() {
        let c = PinholeCamera::from_hfov(90.0, 32, 24).unwrap();
        let d = room_depth(&c, &Sim3::identity());
        let rep = reproject(&c, &d.view(), &Sim3::identity(), &d.view(), None, 1e-4).unwrap();
        for (v, z) in rep.valid.iter().zip(d.iter()) {
            assert_eq!(*v, depth_is_valid(*z));
        }
        // a point moved behind the destination camera never lands
        let behind = Sim3::rigid(Rotation3::identity(), Vector3::new(0.0, 0.0, 100.0)).unwrap();
        let rep = reproject(&c, &d.view(), &behind, &d.view(), None, 0.1).unwrap();
        assert!(rep.valid.iter().all(|v| !*v) && rep.depth.iter().all(|z| z.is_nan()));
    }
}
