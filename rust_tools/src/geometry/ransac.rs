//! Robust Sim(3) registration of 3D correspondences (paper eqs. sim3_correspondence,
//! app_robust_sim3, app_scale_constraint): RANSAC over 3-point minimal sets, a local
//! optimisation (LO) step on each new best consensus, then IRLS with a Cauchy loss on the
//! inliers, each weighted by its correspondence weight (eq. app_matching_weight).
//!
//! Hypotheses are scored with the truncated quadratic (MSAC) cost `sum_i w_i min(r_i^2, tau^2)`,
//! `r_i = |dst_i - T(src_i)|`, scanned in chunks that stop as soon as the partial cost exceeds
//! the best so far. A minimal sample is fitted only if its three edge lengths agree with one
//! common scale within `2 tau` (what three inliers must satisfy), which discards most samples
//! that contain an outlier without touching the other points. The iteration count adapts to
//! the best inlier ratio `e`: `k = log(1 - confidence) / log(1 - e^3)`.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use crate::error::{ToolError, ToolResult};
use crate::geometry::umeyama::{check_weights, fit_sim3_indexed};
use crate::geometry::Sim3;
use crate::interrupt::Budget;

/// Parameters of [`ransac_sim3`]; `Default` gives the paper's values where it has them.
#[derive(Debug, Clone, PartialEq)]
pub struct RansacParams {
    /// Inlier threshold `tau` on `|dst_i - T(src_i)|`, in the units of `dst` (metres; paper
    /// hyperparameter table: 0.10 m).
    pub inlier_threshold: f64,
    /// Upper bound on the number of minimal samples drawn.
    pub max_iterations: usize,
    /// Probability of having drawn one all-inlier sample when the adaptive loop stops.
    pub confidence: f64,
    /// Bound `eps_s` on `|log s|` (eq. app_scale_constraint); `f64::INFINITY` disables it.
    pub max_log_scale: f64,
    /// Smallest consensus set accepted, `N_min^inlier`.
    pub min_inliers: usize,
    /// Seed of the sampling generator (PCG-64); equal inputs and seed give equal results.
    pub seed: u64,
    /// IRLS iterations of the final robust refinement (0 keeps the RANSAC/LO estimate).
    pub refine_iterations: usize,
}

impl Default for RansacParams {
    fn default() -> Self {
        Self {
            inlier_threshold: 0.10,
            max_iterations: 10_000,
            confidence: 0.999,
            max_log_scale: f64::INFINITY,
            min_inliers: 30,
            seed: 0,
            refine_iterations: 10,
        }
    }
}

/// Most RANSAC iterations a call may ask for (100x the default; the adaptive stop ends far sooner).
pub const MAX_RANSAC_ITERATIONS: usize = 1_000_000;
/// Most IRLS refinement iterations (it converges in a few).
pub const MAX_REFINE_ITERATIONS: usize = 1000;

impl RansacParams {
    fn validate(&self) -> ToolResult<()> {
        if !(self.inlier_threshold.is_finite() && self.inlier_threshold > 0.0) {
            return Err(ToolError::value(format!(
                "inlier_threshold must be finite and > 0, got {}",
                self.inlier_threshold
            )));
        }
        if !(self.confidence > 0.0 && self.confidence < 1.0) {
            return Err(ToolError::value(format!("confidence must be in (0, 1), got {}", self.confidence)));
        }
        if self.max_iterations == 0 || self.max_iterations > MAX_RANSAC_ITERATIONS {
            return Err(ToolError::value(format!(
                "max_iterations must be in [1, {MAX_RANSAC_ITERATIONS}], got {}",
                self.max_iterations
            )));
        }
        if self.refine_iterations > MAX_REFINE_ITERATIONS {
            return Err(ToolError::value(format!(
                "refine_iterations must be <= {MAX_REFINE_ITERATIONS}, got {}",
                self.refine_iterations
            )));
        }
        if self.max_log_scale.is_nan() || self.max_log_scale < 0.0 {
            return Err(ToolError::value(format!("max_log_scale must be >= 0, got {}", self.max_log_scale)));
        }
        if self.min_inliers < 3 {
            return Err(ToolError::value(format!("min_inliers must be >= 3, got {}", self.min_inliers)));
        }
        Ok(())
    }
}

/// The outcome of a registration. When `ok` is false, `reason` says why and `transform` is
/// the best estimate found (identity if none): the caller keeps its previous pose.
#[derive(Debug, Clone, PartialEq)]
pub struct Registration {
    /// `T_src_to_dst` with `dst ≈ s R src + t`.
    pub transform: Sim3,
    /// Per correspondence: residual below the inlier threshold under `transform` (and weight > 0).
    pub inliers: Vec<bool>,
    /// Whether the estimate passed every acceptance test.
    pub ok: bool,
    /// `"ok"`, or the first failed test in words.
    pub reason: String,
    /// Number of `true` entries of `inliers`.
    pub num_inliers: usize,
    /// Root mean square residual over the inliers, in the units of `dst` (NaN without inliers).
    pub rmse: f64,
    /// Minimal samples drawn.
    pub iterations: usize,
}

/// Structure-of-arrays copy of the usable correspondences, for the scoring loop.
struct Soa {
    sx: Vec<f64>,
    sy: Vec<f64>,
    sz: Vec<f64>,
    dx: Vec<f64>,
    dy: Vec<f64>,
    dz: Vec<f64>,
    w: Vec<f64>,
}

/// A hypothesis as `M = s R` (row-major) and `t`.
#[derive(Clone, Copy)]
struct Hyp {
    m: [f64; 9],
    t: [f64; 3],
}

impl Hyp {
    fn from_sim3(s: &Sim3) -> Self {
        let r = s.rotation.matrix() * s.scale;
        Self {
            m: [
                r[(0, 0)],
                r[(0, 1)],
                r[(0, 2)],
                r[(1, 0)],
                r[(1, 1)],
                r[(1, 2)],
                r[(2, 0)],
                r[(2, 1)],
                r[(2, 2)],
            ],
            t: [s.translation.x, s.translation.y, s.translation.z],
        }
    }
}

const CHUNK: usize = 64;

/// MSAC cost and inlier count of `h`; `None` as soon as the cost exceeds `bail`.
fn score(h: &Hyp, p: &Soa, tau2: f64, bail: f64) -> Option<(f64, usize)> {
    let n = p.w.len();
    let [m0, m1, m2, m3, m4, m5, m6, m7, m8] = h.m;
    let [t0, t1, t2] = h.t;
    let mut cost = 0.0;
    let mut count = 0usize;
    let mut start = 0;
    while start < n {
        let end = (start + CHUNK).min(n);
        let (sx, sy, sz) = (&p.sx[start..end], &p.sy[start..end], &p.sz[start..end]);
        let (dx, dy, dz) = (&p.dx[start..end], &p.dy[start..end], &p.dz[start..end]);
        let w = &p.w[start..end];
        let mut c = 0.0;
        let mut k = 0usize;
        for i in 0..w.len() {
            let ex = m0 * sx[i] + m1 * sy[i] + m2 * sz[i] + t0 - dx[i];
            let ey = m3 * sx[i] + m4 * sy[i] + m5 * sz[i] + t1 - dy[i];
            let ez = m6 * sx[i] + m7 * sy[i] + m8 * sz[i] + t2 - dz[i];
            let r2 = ex * ex + ey * ey + ez * ez;
            c += w[i] * r2.min(tau2);
            k += usize::from(r2 < tau2);
        }
        cost += c;
        count += k;
        if cost > bail {
            return None;
        }
        start = end;
    }
    Some((cost, count))
}

/// Indices (into the compact arrays) with residual below `tau` under `h`.
fn collect_inliers(h: &Hyp, p: &Soa, tau2: f64, out: &mut Vec<usize>) {
    out.clear();
    let [m0, m1, m2, m3, m4, m5, m6, m7, m8] = h.m;
    let [t0, t1, t2] = h.t;
    for i in 0..p.w.len() {
        let ex = m0 * p.sx[i] + m1 * p.sy[i] + m2 * p.sz[i] + t0 - p.dx[i];
        let ey = m3 * p.sx[i] + m4 * p.sy[i] + m5 * p.sz[i] + t1 - p.dy[i];
        let ez = m6 * p.sx[i] + m7 * p.sy[i] + m8 * p.sz[i] + t2 - p.dz[i];
        if ex * ex + ey * ey + ez * ez < tau2 {
            out.push(i);
        }
    }
}

/// Samples whose edge lengths cannot come from three inliers of one similarity, or whose
/// source triangle is too thin to fix a rotation, are skipped without fitting.
fn sample_is_plausible(src: &[Vector3<f64>], dst: &[Vector3<f64>], idx: [usize; 3], tau: f64) -> bool {
    let [a, b, c] = idx;
    let (s_ab, s_ac, s_bc) = (src[b] - src[a], src[c] - src[a], src[c] - src[b]);
    let (ls_ab, ls_ac, ls_bc) = (s_ab.norm(), s_ac.norm(), s_bc.norm());
    // sine of the angle at `a` at least 0.02
    if s_ab.cross(&s_ac).norm() < 0.02 * ls_ab * ls_ac || ls_ab * ls_ac == 0.0 {
        return false;
    }
    let ld_ab = (dst[b] - dst[a]).norm();
    let ld_ac = (dst[c] - dst[a]).norm();
    let ld_bc = (dst[c] - dst[b]).norm();
    let s_hat = ((ld_ab * ld_ab + ld_ac * ld_ac + ld_bc * ld_bc)
        / (ls_ab * ls_ab + ls_ac * ls_ac + ls_bc * ls_bc))
        .sqrt();
    let tol = 2.0 * tau;
    (ld_ab - s_hat * ls_ab).abs() <= tol
        && (ld_ac - s_hat * ls_ac).abs() <= tol
        && (ld_bc - s_hat * ls_bc).abs() <= tol
}

fn required_iterations(inliers: usize, n: usize, confidence: f64, cap: usize) -> usize {
    let e = inliers as f64 / n as f64;
    let p_good = e * e * e;
    if p_good >= 1.0 - 1e-15 {
        return 1;
    }
    if p_good <= 0.0 {
        return cap;
    }
    let k = (1.0 - confidence).ln() / (1.0 - p_good).ln();
    if k.is_finite() {
        (k.ceil() as usize).clamp(1, cap)
    } else {
        cap
    }
}

/// Robustly estimates `T_src_to_dst` with `dst_i ≈ s R src_i + t` from correspondences
/// `src[i] <-> dst[i]`, optionally weighted (`weights[i] >= 0`; zero-weight pairs are ignored:
/// never sampled, never counted, never inliers).
///
/// Errors only on malformed input (mismatched lengths, non-finite values, negative weights,
/// no correspondence at all, bad parameters); too little support, no consensus or a scale
/// outside the bound come back as `ok == false` with a reason.
pub fn ransac_sim3(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    weights: Option<&[f64]>,
    params: &RansacParams,
) -> ToolResult<Registration> {
    params.validate()?;
    let n = src.len();
    if dst.len() != n {
        return Err(ToolError::shape(format!("src has {n} points but dst has {}", dst.len())));
    }
    if n == 0 {
        return Err(ToolError::degenerate("no correspondences"));
    }
    check_weights(n, weights)?;
    for (name, pts) in [("src", src), ("dst", dst)] {
        if let Some(i) = pts.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(ToolError::value(format!("{name}: point {i} is not finite")));
        }
    }

    let active: Vec<usize> = (0..n).filter(|&i| weights.is_none_or(|w| w[i] > 0.0)).collect();
    let m = active.len();
    let fail = |transform: Sim3, reason: String, iterations: usize| Registration {
        transform,
        inliers: vec![false; n],
        ok: false,
        reason,
        num_inliers: 0,
        rmse: f64::NAN,
        iterations,
    };
    let needed = params.min_inliers.max(3);
    if m < needed {
        return Ok(fail(
            Sim3::identity(),
            format!("only {m} usable correspondences, need at least {needed}"),
            0,
        ));
    }

    let csrc: Vec<Vector3<f64>> = active.iter().map(|&i| src[i]).collect();
    let cdst: Vec<Vector3<f64>> = active.iter().map(|&i| dst[i]).collect();
    let soa = Soa {
        sx: csrc.iter().map(|p| p.x).collect(),
        sy: csrc.iter().map(|p| p.y).collect(),
        sz: csrc.iter().map(|p| p.z).collect(),
        dx: cdst.iter().map(|p| p.x).collect(),
        dy: cdst.iter().map(|p| p.y).collect(),
        dz: cdst.iter().map(|p| p.z).collect(),
        w: active.iter().map(|&i| weights.map_or(1.0, |w| w[i])).collect(),
    };
    let tau = params.inlier_threshold;
    let tau2 = tau * tau;
    let cw = &soa.w;

    let mut rng = Pcg64::seed_from_u64(params.seed);
    let mut best: Option<(Sim3, f64, usize)> = None;
    let mut budget = params.max_iterations;
    let mut iterations = 0usize;
    let mut buf: Vec<usize> = Vec::with_capacity(m);
    let mut work = Budget::new();
    while iterations < budget {
        iterations += 1;
        work.spend(m as u64)?;
        let a = rng.random_range(0..m);
        let mut b = rng.random_range(0..m);
        while b == a {
            b = rng.random_range(0..m);
        }
        let mut c = rng.random_range(0..m);
        while c == a || c == b {
            c = rng.random_range(0..m);
        }
        if !sample_is_plausible(&csrc, &cdst, [a, b, c], tau) {
            continue;
        }
        let Ok(hyp) = fit_sim3_indexed(&csrc, &cdst, [a, b, c].into_iter(), |_| 1.0) else {
            continue;
        };
        let bail = best.as_ref().map_or(f64::INFINITY, |b| b.1);
        let Some((mut cost, mut count)) = score(&Hyp::from_sim3(&hyp), &soa, tau2, bail) else {
            continue;
        };
        // local optimisation: refit on the consensus set while the cost decreases
        let mut cur = hyp;
        for _ in 0..4 {
            collect_inliers(&Hyp::from_sim3(&cur), &soa, tau2, &mut buf);
            let Ok(refit) = fit_sim3_indexed(&csrc, &cdst, buf.iter().copied(), |i| cw[i]) else {
                break;
            };
            match score(&Hyp::from_sim3(&refit), &soa, tau2, cost) {
                Some((c2, k2)) if c2 < cost => {
                    cur = refit;
                    cost = c2;
                    count = k2;
                }
                _ => break,
            }
        }
        best = Some((cur, cost, count));
        budget = required_iterations(count, m, params.confidence, params.max_iterations);
    }

    let Some((estimate, _, _)) = best else {
        return Ok(fail(
            Sim3::identity(),
            format!("no non-degenerate consistent minimal sample in {iterations} iterations"),
            iterations,
        ));
    };

    // IRLS with a Cauchy loss on the consensus set, weights times correspondence weights
    let mut transform = estimate;
    collect_inliers(&Hyp::from_sim3(&transform), &soa, tau2, &mut buf);
    let cauchy = 0.5 * tau;
    let mut robust_w = vec![0.0; m];
    for _ in 0..params.refine_iterations {
        for &i in &buf {
            let r = (cdst[i] - transform.apply(&csrc[i])).norm() / cauchy;
            robust_w[i] = cw[i] / (1.0 + r * r);
        }
        let Ok(next) = fit_sim3_indexed(&csrc, &cdst, buf.iter().copied(), |i| robust_w[i]) else {
            break;
        };
        let change = (next.matrix() - transform.matrix()).abs().max();
        transform = next;
        if change < 1e-12 {
            break;
        }
    }

    let mut inliers = vec![false; n];
    let mut num_inliers = 0usize;
    let mut sq = 0.0;
    for (k, &i) in active.iter().enumerate() {
        let r2 = (cdst[k] - transform.apply(&csrc[k])).norm_squared();
        if r2 < tau2 {
            inliers[i] = true;
            num_inliers += 1;
            sq += r2;
        }
    }
    let rmse = if num_inliers > 0 { (sq / num_inliers as f64).sqrt() } else { f64::NAN };
    let log_s = transform.scale.ln();
    let (ok, reason) = if num_inliers < needed {
        (false, format!("only {num_inliers} inliers, need at least {needed}"))
    } else if log_s.abs() > params.max_log_scale {
        (
            false,
            format!(
                "scale change |log s| = {:.4} exceeds the bound {:.4}",
                log_s.abs(),
                params.max_log_scale
            ),
        )
    } else {
        (true, "ok".to_string())
    };
    Ok(Registration { transform, inliers, ok, reason, num_inliers, rmse, iterations })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::Rng;

    /// Points 0.5-8 m in front of a camera looking along -z, a transform, noisy inliers and
    /// outliers drawn from the same volume.
    fn scene(
        n: usize,
        outlier_ratio: f64,
        truth: &Sim3,
        noise: f64,
        seed: u64,
    ) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>, Vec<bool>) {
        let mut rng = Pcg64::seed_from_u64(seed);
        let volume = |rng: &mut Pcg64| {
            let z = -rng.random_range(0.5..8.0);
            Vector3::new(rng.random_range(-1.0..1.0) * -z, rng.random_range(-0.8..0.8) * -z, z)
        };
        let mut src = Vec::with_capacity(n);
        let mut dst = Vec::with_capacity(n);
        let mut is_in = Vec::with_capacity(n);
        for _ in 0..n {
            let p = volume(&mut rng);
            src.push(p);
            if rng.random_bool(outlier_ratio) {
                dst.push(volume(&mut rng));
                is_in.push(false);
            } else {
                let e = Vector3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                );
                dst.push(truth.apply(&p) + e * noise);
                is_in.push(true);
            }
        }
        (src, dst, is_in)
    }

    fn rot_err_deg(a: &Sim3, b: &Sim3) -> f64 {
        a.rotation.rotation_to(&b.rotation).angle().to_degrees()
    }

    #[test]
    fn recovers_transform_with_40_percent_outliers_precisely() {
        let truth = Sim3::from_params(1.05, [0.05, 0.2, -0.03, 0.97], [0.3, -0.1, 0.4]).unwrap();
        let (src, dst, is_in) = scene(2000, 0.4, &truth, 0.01, 1);
        let reg = ransac_sim3(&src, &dst, None, &RansacParams::default()).unwrap();
        assert!(reg.ok, "{}", reg.reason);
        assert!(rot_err_deg(&reg.transform, &truth) < 0.05);
        assert!((reg.transform.translation - truth.translation).norm() < 0.01);
        assert!((reg.transform.scale - truth.scale).abs() < 0.002);
        // nearly every true inlier is found (box noise of 0.01 m never crosses 0.10 m)
        let found = is_in.iter().zip(&reg.inliers).filter(|(t, f)| **t && **f).count();
        assert_eq!(found, is_in.iter().filter(|t| **t).count());
        assert!(reg.iterations < 200, "adaptive stop expected, ran {}", reg.iterations);
        assert!(reg.rmse < 0.02);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        #[test]
        fn recovers_random_transform_with_half_outliers(
            s in 0.5f64..2.0,
            q in prop::array::uniform4(-1.0f64..1.0),
            t in prop::array::uniform3(-2.0f64..2.0),
            seed in 0u64..1000,
        ) {
            prop_assume!(q.iter().map(|v| v * v).sum::<f64>() > 0.05);
            let truth = Sim3::from_params(s, q, t).unwrap();
            let (src, dst, _) = scene(400, 0.5, &truth, 0.005, seed);
            let params = RansacParams { seed, ..RansacParams::default() };
            let reg = ransac_sim3(&src, &dst, None, &params).unwrap();
            prop_assert!(reg.ok, "{}", reg.reason);
            prop_assert!(rot_err_deg(&reg.transform, &truth) < 0.2);
            prop_assert!((reg.transform.translation - truth.translation).norm() < 0.02);
            prop_assert!((reg.transform.scale / truth.scale).ln().abs() < 0.003);
        }
    }

    #[test]
    fn same_seed_same_result_and_weights_silence_points() {
        let truth = Sim3::from_params(0.9, [0.0, 0.1, 0.0, 1.0], [0.0, 0.0, -0.25]).unwrap();
        let (src, dst, is_in) = scene(300, 0.3, &truth, 0.01, 5);
        let p = RansacParams { seed: 42, ..RansacParams::default() };
        let a = ransac_sim3(&src, &dst, None, &p).unwrap();
        let b = ransac_sim3(&src, &dst, None, &p).unwrap();
        assert_eq!(a, b);
        // zero weight on every outlier: the outliers can never be inliers
        let w: Vec<f64> = is_in.iter().map(|&t| if t { 1.0 } else { 0.0 }).collect();
        let c = ransac_sim3(&src, &dst, Some(&w), &p).unwrap();
        assert!(c.ok);
        assert!(c.inliers.iter().zip(&is_in).all(|(f, t)| !*f || *t));
    }

    #[test]
    fn reports_rather_than_clamps_a_scale_outside_the_bound() {
        let truth = Sim3::from_params(1.3, [0.0, 0.0, 0.0, 1.0], [0.1, 0.0, 0.0]).unwrap();
        let (src, dst, _) = scene(500, 0.2, &truth, 0.005, 9);
        let p = RansacParams { max_log_scale: 0.1, ..RansacParams::default() };
        let reg = ransac_sim3(&src, &dst, None, &p).unwrap();
        assert!(!reg.ok);
        assert!(reg.reason.contains("scale"), "{}", reg.reason);
        assert!((reg.transform.scale - 1.3).abs() < 0.01, "the estimate itself is not clamped");
    }

    #[test]
    fn under_supported_and_pure_noise_inputs_are_reported() {
        let truth = Sim3::identity();
        let (src, dst, _) = scene(20, 0.0, &truth, 0.0, 2);
        let reg = ransac_sim3(&src, &dst, None, &RansacParams::default()).unwrap();
        assert!(!reg.ok && reg.reason.contains("usable"), "{}", reg.reason);
        let (src, dst, _) = scene(500, 1.0, &truth, 0.0, 3);
        let reg =
            ransac_sim3(&src, &dst, None, &RansacParams { max_iterations: 2000, ..RansacParams::default() })
                .unwrap();
        assert!(!reg.ok, "random pairs must not reach 30 inliers: {}", reg.num_inliers);
    }

    #[test]
    fn malformed_input_is_an_error() {
        let p = RansacParams::default();
        let pts = vec![Vector3::new(0.0, 0.0, 0.0); 4];
        assert!(matches!(ransac_sim3(&[], &[], None, &p), Err(ToolError::Degenerate(_))));
        assert!(matches!(ransac_sim3(&pts, &pts[..3], None, &p), Err(ToolError::Shape(_))));
        let mut bad = pts.clone();
        bad[1].y = f64::NAN;
        assert!(matches!(ransac_sim3(&bad, &pts, None, &p), Err(ToolError::Value(_))));
        let p_bad = RansacParams { inlier_threshold: -1.0, ..RansacParams::default() };
        assert!(matches!(ransac_sim3(&pts, &pts, None, &p_bad), Err(ToolError::Value(_))));
        // the work a call may ask for is bounded
        for p_bad in [
            RansacParams { max_iterations: MAX_RANSAC_ITERATIONS + 1, ..RansacParams::default() },
            RansacParams { refine_iterations: MAX_REFINE_ITERATIONS + 1, ..RansacParams::default() },
        ] {
            assert!(matches!(ransac_sim3(&pts, &pts, None, &p_bad), Err(ToolError::Value(_))));
        }
    }

    #[test]
    fn an_installed_check_interrupts_the_iterations() {
        fn stop() -> bool {
            true
        }
        let (src, dst, _) = scene(500, 1.0, &Sim3::identity(), 0.0, 3);
        let p = RansacParams { max_iterations: MAX_RANSAC_ITERATIONS, ..RansacParams::default() };
        let got = crate::interrupt::with_check(stop, || ransac_sim3(&src, &dst, None, &p));
        assert_eq!(got, Err(ToolError::Interrupted));
    }
}
