//! Ground plane and metric scale (paper eqs. ground_points_app, height_scale, initial_scale_app).
//!
//! The plane `n^T x + b = 0` is fitted to candidate ground points in the camera frame by
//! RANSAC (3-point planes, weighted truncated-quadratic cost, adaptive iteration count, only
//! hypotheses whose normal is within the allowed tilt of the expected vertical), then refitted
//! by confidence-weighted PCA on the inliers (re-selected three times). The normal is oriented
//! toward the camera, so `b > 0` is the camera-to-plane distance in the units of the points.
//!
//! Monocular points carry an unknown scale, so both distance tolerances are relative: fractions
//! of the median distance of the points from the camera. The fit is therefore invariant to
//! the scale of the reconstruction (scaling every point by `k` scales `b` by `k`).

use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use crate::error::{ToolError, ToolResult};
use crate::geometry::ransac::MAX_RANSAC_ITERATIONS;
use crate::geometry::umeyama::check_weights;
use crate::interrupt::Budget;

/// Parameters of [`fit_ground_plane`].
#[derive(Debug, Clone, PartialEq)]
pub struct GroundParams {
    /// RANSAC inlier distance to the plane, as a fraction of the median point range.
    pub inlier_threshold_rel: f64,
    /// `N_min^gnd`: fewest inliers accepted.
    pub min_inliers: usize,
    /// The expected up direction in the camera frame (normalised internally); `+y` for a
    /// level Habitat camera.
    pub up: Vector3<f64>,
    /// Largest accepted angle between the normal and `up`, degrees.
    pub max_normal_angle_deg: f64,
    /// Largest accepted weighted RMS point-to-plane residual of the inliers, as a fraction of
    /// the median point range.
    pub max_residual_rel: f64,
    /// Upper bound on RANSAC samples.
    pub max_iterations: usize,
    /// RANSAC stopping confidence.
    pub confidence: f64,
    /// Seed of the sampling generator.
    pub seed: u64,
}

impl Default for GroundParams {
    fn default() -> Self {
        Self {
            inlier_threshold_rel: 0.02,
            min_inliers: 200,
            up: Vector3::new(0.0, 1.0, 0.0),
            max_normal_angle_deg: 15.0,
            max_residual_rel: 0.01,
            max_iterations: 1000,
            confidence: 0.999,
            seed: 0,
        }
    }
}

/// A fitted ground plane `normal . x + offset = 0` with its acceptance verdict.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundPlane {
    /// Unit normal pointing from the plane toward the camera.
    pub normal: Vector3<f64>,
    /// `b = |b|`, the camera-to-plane distance in the units of the points.
    pub offset: f64,
    /// Per input point: within the inlier distance of the final plane (and weight > 0).
    pub inliers: Vec<bool>,
    /// Number of inliers.
    pub num_inliers: usize,
    /// Weighted RMS point-to-plane distance of the inliers, units of the points.
    pub residual_rms: f64,
    /// Angle between `normal` and the expected up direction, degrees.
    pub normal_angle_deg: f64,
    /// The median distance of the points from the camera that the tolerances scale with.
    pub reference_length: f64,
    /// Whether every acceptance test passed.
    pub ok: bool,
    /// `"ok"` or the first failed test.
    pub reason: String,
}

fn orient(normal: Vector3<f64>, point: &Vector3<f64>) -> (Vector3<f64>, f64) {
    let b = -normal.dot(point);
    if b < 0.0 {
        (-normal, -b)
    } else {
        (normal, b)
    }
}

/// Weighted PCA plane of the selected points: `(normal, offset)` oriented toward the origin.
fn weighted_plane(points: &[Vector3<f64>], weights: &[f64], sel: &[usize]) -> Option<(Vector3<f64>, f64)> {
    let total: f64 = sel.iter().map(|&i| weights[i]).sum();
    if sel.len() < 3 || total <= 0.0 {
        return None;
    }
    let c = sel.iter().fold(Vector3::zeros(), |acc, &i| acc + points[i] * weights[i]) / total;
    let cov = sel.iter().fold(Matrix3::zeros(), |acc, &i| {
        let d = points[i] - c;
        acc + d * d.transpose() * weights[i]
    }) / total;
    let eig = cov.symmetric_eigen();
    let k = eig.eigenvalues.imin();
    let n: Vector3<f64> = eig.eigenvectors.column(k).into_owned();
    let norm = n.norm();
    if norm.is_nan() || norm <= 0.5 || !n.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some(orient(n / norm, &c))
}

/// Fits the ground plane to `points` (camera frame, e.g. the high-confidence ground pixels of
/// eq. ground_points_app), weighted by `weights` (VGGT confidence; zero-weight points are
/// ignored). Errors only on malformed input; a plane that fails a test has `ok == false`.
pub fn fit_ground_plane(
    points: &[Vector3<f64>],
    weights: Option<&[f64]>,
    params: &GroundParams,
) -> ToolResult<GroundPlane> {
    validate(params)?;
    let n = points.len();
    if n == 0 {
        return Err(ToolError::degenerate("no ground points"));
    }
    check_weights(n, weights)?;
    if let Some(i) = points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(ToolError::value(format!("points: point {i} is not finite")));
    }
    let up = params.up.normalize();
    let w: Vec<f64> = weights.map_or_else(|| vec![1.0; n], <[f64]>::to_vec);
    let active: Vec<usize> = (0..n).filter(|&i| w[i] > 0.0).collect();
    let mut ranges: Vec<f64> = active.iter().map(|&i| points[i].norm()).collect();
    let reference_length = if ranges.is_empty() {
        0.0
    } else {
        let mid = ranges.len() / 2;
        *ranges.select_nth_unstable_by(mid, f64::total_cmp).1
    };
    let mut plane = GroundPlane {
        normal: up,
        offset: 0.0,
        inliers: vec![false; n],
        num_inliers: 0,
        residual_rms: f64::NAN,
        normal_angle_deg: f64::NAN,
        reference_length,
        ok: false,
        reason: String::new(),
    };
    let needed = params.min_inliers.max(3);
    if active.len() < needed {
        plane.reason = format!("only {} usable points, need at least {needed}", active.len());
        return Ok(plane);
    }
    if reference_length.is_nan() || reference_length <= 0.0 {
        plane.reason = "points coincide with the camera centre".to_string();
        return Ok(plane);
    }
    let tau = params.inlier_threshold_rel * reference_length;
    let tau2 = tau * tau;
    let cos_max = params.max_normal_angle_deg.to_radians().cos();
    let m = active.len();

    let mut rng = Pcg64::seed_from_u64(params.seed);
    let mut best: Option<(Vector3<f64>, f64, f64, usize)> = None; // normal, offset, cost, count
    let mut budget = params.max_iterations;
    let mut it = 0;
    let mut work = Budget::new();
    while it < budget {
        it += 1;
        work.spend(m as u64)?;
        let a = active[rng.random_range(0..m)];
        let b = active[rng.random_range(0..m)];
        let c = active[rng.random_range(0..m)];
        let cr = (points[b] - points[a]).cross(&(points[c] - points[a]));
        let len = cr.norm();
        if len.is_nan() || len <= 1e-12 * reference_length * reference_length {
            continue;
        }
        let (nrm, off) = orient(cr / len, &points[a]);
        if nrm.dot(&up) < cos_max {
            continue;
        }
        let bail = best.map_or(f64::INFINITY, |b| b.2);
        let mut cost = 0.0;
        let mut count = 0;
        let mut bailed = false;
        for (k, &i) in active.iter().enumerate() {
            let d = nrm.dot(&points[i]) + off;
            let d2 = d * d;
            cost += w[i] * d2.min(tau2);
            count += usize::from(d2 < tau2);
            if k % 64 == 63 && cost > bail {
                bailed = true;
                break;
            }
        }
        if bailed || cost > bail {
            continue;
        }
        best = Some((nrm, off, cost, count));
        let e = count as f64 / m as f64;
        let p = e * e * e;
        budget = if p >= 1.0 {
            it
        } else {
            let k = (1.0 - params.confidence).ln() / (1.0 - p).ln();
            if k.is_finite() {
                (k.ceil() as usize).clamp(1, params.max_iterations)
            } else {
                params.max_iterations
            }
        };
    }
    let Some((mut normal, mut offset, _, _)) = best else {
        plane.reason =
            format!("no plane within {} deg of the vertical in {it} samples", params.max_normal_angle_deg);
        return Ok(plane);
    };

    let mut sel: Vec<usize> = Vec::with_capacity(m);
    for _ in 0..3 {
        sel.clear();
        sel.extend(active.iter().copied().filter(|&i| {
            let d = normal.dot(&points[i]) + offset;
            d * d < tau2
        }));
        match weighted_plane(points, &w, &sel) {
            Some((nn, oo)) => {
                normal = nn;
                offset = oo;
            }
            None => break,
        }
    }
    let mut sq = 0.0;
    let mut wsum = 0.0;
    for &i in &active {
        let d = normal.dot(&points[i]) + offset;
        if d * d < tau2 {
            plane.inliers[i] = true;
            plane.num_inliers += 1;
            sq += w[i] * d * d;
            wsum += w[i];
        }
    }
    plane.normal = normal;
    plane.offset = offset;
    plane.residual_rms = if wsum > 0.0 { (sq / wsum).sqrt() } else { f64::NAN };
    plane.normal_angle_deg = normal.dot(&up).clamp(-1.0, 1.0).acos().to_degrees();
    plane.reason = if plane.num_inliers < needed {
        format!("only {} ground inliers, need at least {needed}", plane.num_inliers)
    } else if plane.normal_angle_deg > params.max_normal_angle_deg {
        format!(
            "normal is {:.1} deg from the vertical (limit {})",
            plane.normal_angle_deg, params.max_normal_angle_deg
        )
    } else if plane.residual_rms.is_nan() || plane.residual_rms > params.max_residual_rel * reference_length {
        format!(
            "weighted residual {:.4} exceeds {:.4} ({} of the median range)",
            plane.residual_rms,
            params.max_residual_rel * reference_length,
            params.max_residual_rel
        )
    } else if offset.is_nan() || offset <= 1e-9 * reference_length {
        "the plane passes through the camera".to_string()
    } else {
        plane.ok = true;
        "ok".to_string()
    };
    Ok(plane)
}

fn validate(p: &GroundParams) -> ToolResult<()> {
    for (name, v) in
        [("inlier_threshold_rel", p.inlier_threshold_rel), ("max_residual_rel", p.max_residual_rel)]
    {
        if !(v.is_finite() && v > 0.0) {
            return Err(ToolError::value(format!("{name} must be finite and > 0, got {v}")));
        }
    }
    if !(p.max_normal_angle_deg > 0.0 && p.max_normal_angle_deg <= 90.0) {
        return Err(ToolError::value(format!(
            "max_normal_angle_deg must be in (0, 90], got {}",
            p.max_normal_angle_deg
        )));
    }
    if !(p.up.iter().all(|v| v.is_finite()) && p.up.norm() > 1e-12) {
        return Err(ToolError::value("up must be a finite non-zero vector"));
    }
    if !(p.confidence > 0.0 && p.confidence < 1.0) {
        return Err(ToolError::value(format!("confidence must be in (0, 1), got {}", p.confidence)));
    }
    if p.max_iterations == 0 || p.max_iterations > MAX_RANSAC_ITERATIONS {
        return Err(ToolError::value(format!(
            "max_iterations must be in [1, {MAX_RANSAC_ITERATIONS}], got {}",
            p.max_iterations
        )));
    }
    Ok(())
}

/// The per-frame scale `s_t = h_cam / |b_t|` (eq. height_scale) if the plane was accepted and
/// the scale lies in `[scale_min, scale_max]`, else `None`.
pub fn scale_from_ground(
    plane: &GroundPlane,
    camera_height_m: f64,
    scale_min: f64,
    scale_max: f64,
) -> ToolResult<Option<f64>> {
    if !(camera_height_m.is_finite() && camera_height_m > 0.0) {
        return Err(ToolError::value(format!(
            "camera_height_m must be finite and > 0, got {camera_height_m}"
        )));
    }
    if !(scale_min > 0.0 && scale_min <= scale_max && scale_max.is_finite()) {
        return Err(ToolError::value(format!(
            "need 0 < scale_min <= scale_max, got [{scale_min}, {scale_max}]"
        )));
    }
    if !plane.ok || plane.offset.is_nan() || plane.offset <= 0.0 {
        return Ok(None);
    }
    let s = camera_height_m / plane.offset;
    Ok((s >= scale_min && s <= scale_max).then_some(s))
}

/// `s0 = median{s_t | t valid}` (eq. initial_scale); `None` entries, NaN and non-positive
/// values are invalid frames. `None` when fewer than `min_frames` frames are valid. An even
/// count takes the mean of the two middle values.
pub fn initial_scale(scales: &[Option<f64>], min_frames: usize) -> ToolResult<Option<f64>> {
    if min_frames == 0 {
        return Err(ToolError::value("min_frames must be >= 1"));
    }
    let mut v: Vec<f64> = scales.iter().filter_map(|s| *s).filter(|s| s.is_finite() && *s > 0.0).collect();
    if v.len() < min_frames {
        return Ok(None);
    }
    v.sort_by(f64::total_cmp);
    let mid = v.len() / 2;
    Ok(Some(if v.len() % 2 == 1 { v[mid] } else { 0.5 * (v[mid - 1] + v[mid]) }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    /// Ground points seen by a camera `height` above the floor, pitched down by `pitch` rad,
    /// with `clutter` points scattered above the floor and uniform noise `noise` in height.
    fn ground_scene(
        height: f64,
        pitch: f64,
        n: usize,
        clutter: usize,
        noise: f64,
        seed: u64,
    ) -> (Vec<Vector3<f64>>, Vector3<f64>) {
        let mut rng = Pcg64::seed_from_u64(seed);
        // world-to-camera rotation of a camera pitched down by `pitch` about x
        let r_cam_to_world = Rotation3::from_euler_angles(-pitch, 0.0, 0.0);
        let r_w2c = r_cam_to_world.inverse();
        let mut pts = Vec::new();
        for _ in 0..n {
            let x = rng.random_range(-3.0..3.0);
            let z = -rng.random_range(0.5..6.0);
            let y = -height + rng.random_range(-1.0..1.0) * noise;
            pts.push(r_w2c * Vector3::new(x, y, z));
        }
        for _ in 0..clutter {
            let p = Vector3::new(
                rng.random_range(-3.0..3.0),
                rng.random_range(-1.0..1.0),
                -rng.random_range(0.5..6.0),
            );
            pts.push(r_w2c * p);
        }
        (pts, r_w2c * Vector3::new(0.0, 1.0, 0.0))
    }

    #[test]
    fn recovers_a_known_plane_and_scale() {
        let (pts, up_cam) = ground_scene(1.25, 0.2, 1500, 500, 0.005, 1);
        let plane = fit_ground_plane(&pts, None, &GroundParams::default()).unwrap();
        assert!(plane.ok, "{}", plane.reason);
        assert!((plane.offset - 1.25).abs() < 0.003, "{}", plane.offset);
        assert!((plane.normal - up_cam).norm() < 0.003);
        assert!((plane.normal_angle_deg - 0.2f64.to_degrees()).abs() < 0.2);
        assert!(plane.inliers[..1500].iter().all(|v| *v));
        // metric scale of a reconstruction shrunk by 2.5: s = h_cam / |b| = 2.5
        let shrunk: Vec<Vector3<f64>> = pts.iter().map(|p| p / 2.5).collect();
        let p2 = fit_ground_plane(&shrunk, None, &GroundParams::default()).unwrap();
        assert_eq!(p2.inliers, plane.inliers, "tolerances are relative, so the verdicts match");
        let s = scale_from_ground(&p2, 1.25, 0.05, 20.0).unwrap().unwrap();
        assert!((s - 2.5).abs() < 0.01, "{s}");
        assert_eq!(scale_from_ground(&p2, 1.25, 0.05, 2.0).unwrap(), None);
    }

    #[test]
    fn confidence_weights_steer_the_refit() {
        // two parallel slabs 3 cm apart within the inlier band: the weighted fit follows the heavy one
        let mut pts = Vec::new();
        let mut w = Vec::new();
        let mut rng = Pcg64::seed_from_u64(4);
        for k in 0..800 {
            let y = if k % 2 == 0 { -1.25 } else { -1.22 };
            pts.push(Vector3::new(rng.random_range(-3.0..3.0), y, -rng.random_range(0.5..6.0)));
            w.push(if k % 2 == 0 { 1.0 } else { 1e-3 });
        }
        let params =
            GroundParams { inlier_threshold_rel: 0.03, max_residual_rel: 0.05, ..GroundParams::default() };
        let plane = fit_ground_plane(&pts, Some(&w), &params).unwrap();
        assert!(plane.ok, "{}", plane.reason);
        assert!((plane.offset - 1.25).abs() < 0.002, "{}", plane.offset);
    }

    #[test]
    fn rejects_walls_tilted_planes_noise_and_too_few_points() {
        // a wall only: no hypothesis near the vertical
        let wall: Vec<Vector3<f64>> = (0..600)
            .map(|i| Vector3::new((i % 30) as f64 * 0.1, (i / 30) as f64 * 0.1 - 1.0, -3.0))
            .collect();
        let p = fit_ground_plane(&wall, None, &GroundParams::default()).unwrap();
        assert!(!p.ok && p.reason.contains("vertical"), "{}", p.reason);
        // a floor seen with a 30 degree roll is outside the 15 degree limit
        let r = Rotation3::from_euler_angles(0.0, 0.0, 0.5);
        let (pts, _) = ground_scene(1.25, 0.0, 600, 0, 0.0, 2);
        let rolled: Vec<Vector3<f64>> = pts.iter().map(|p| r * p).collect();
        assert!(!fit_ground_plane(&rolled, None, &GroundParams::default()).unwrap().ok);
        // a thick slab: inliers but a large residual
        let (thick, _) = ground_scene(1.25, 0.0, 1000, 0, 0.1, 3);
        let p = fit_ground_plane(
            &thick,
            None,
            &GroundParams { inlier_threshold_rel: 0.05, ..GroundParams::default() },
        )
        .unwrap();
        assert!(!p.ok && p.reason.contains("residual"), "{}", p.reason);
        let (few, _) = ground_scene(1.25, 0.0, 100, 0, 0.0, 3);
        let p = fit_ground_plane(&few, None, &GroundParams::default()).unwrap();
        assert!(!p.ok && p.reason.contains("usable"), "{}", p.reason);
        assert!(matches!(
            fit_ground_plane(&[], None, &GroundParams::default()),
            Err(ToolError::Degenerate(_))
        ));
    }

    #[test]
    fn initial_scale_is_the_median_of_valid_frames() {
        let s = [Some(2.0), None, Some(f64::NAN), Some(1.0), Some(-1.0), Some(3.0), Some(10.0)];
        assert_eq!(initial_scale(&s, 3).unwrap(), Some(2.5));
        assert_eq!(initial_scale(&s[..4], 3).unwrap(), None);
        assert_eq!(initial_scale(&[Some(1.0), Some(5.0), Some(2.0)], 3).unwrap(), Some(2.0));
        assert!(initial_scale(&s, 0).is_err());
    }
}
