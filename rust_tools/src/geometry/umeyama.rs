//! Weighted closed-form Sim(3) fit (Umeyama 1991), the solver inside RANSAC and IRLS.

use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::error::{ToolError, ToolResult};
use crate::geometry::Sim3;

/// Why a closed-form fit has no unique answer (allocation-free, for the RANSAC inner loop).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum FitFailure {
    /// Fewer than three points carry positive weight.
    TooFewPoints,
    /// The weighted source points coincide.
    Coincident,
    /// The points are (nearly) collinear, so the rotation about their line is free.
    Collinear,
    /// The SVD did not converge or produced a non-finite transform.
    Numerical,
}

impl FitFailure {
    pub(crate) fn to_error(self, support: usize) -> ToolError {
        match self {
            Self::TooFewPoints => {
                ToolError::degenerate(format!("a Sim(3) fit needs at least 3 weighted points, got {support}"))
            }
            Self::Coincident => ToolError::degenerate("source points coincide"),
            Self::Collinear => ToolError::degenerate("points are collinear: rotation is not determined"),
            Self::Numerical => ToolError::degenerate("SVD of the cross-covariance failed"),
        }
    }
}

/// The Umeyama fit over the points selected by `idx` (iterated twice: means, then covariance),
/// each weighted by `weight(i) >= 0`. Callers validate weights; this never allocates.
pub(crate) fn fit_sim3_indexed<I, W>(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    idx: I,
    weight: W,
) -> Result<Sim3, FitFailure>
where
    I: Iterator<Item = usize> + Clone,
    W: Fn(usize) -> f64,
{
    fit_indexed_with(src, dst, idx, weight, FitOptions::default())
}

/// [`fit_sim3_indexed`] with explicit [`FitOptions`].
pub(crate) fn fit_indexed_with<I, W>(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    idx: I,
    weight: W,
    opts: FitOptions,
) -> Result<Sim3, FitFailure>
where
    I: Iterator<Item = usize> + Clone,
    W: Fn(usize) -> f64,
{
    let mut total = 0.0;
    let mut support = 0usize;
    let mut mu_src = Vector3::zeros();
    let mut mu_dst = Vector3::zeros();
    for i in idx.clone() {
        let w = weight(i);
        if w > 0.0 {
            support += 1;
            total += w;
            mu_src += src[i] * w;
            mu_dst += dst[i] * w;
        }
    }
    if support < if opts.allow_collinear { 2 } else { 3 } {
        return Err(FitFailure::TooFewPoints);
    }
    mu_src /= total;
    mu_dst /= total;

    let mut cov = Matrix3::zeros();
    let mut var_src = 0.0;
    for i in idx {
        let w = weight(i);
        if w > 0.0 {
            let a = src[i] - mu_src;
            let b = dst[i] - mu_dst;
            cov += b * a.transpose() * w;
            var_src += w * a.norm_squared();
        }
    }
    cov /= total;
    var_src /= total;
    if var_src <= 1e-18 * (1.0 + mu_src.norm_squared()) {
        return Err(FitFailure::Coincident);
    }
    fit_from_moments(&cov, var_src, &mu_src, &mu_dst, opts)
}

/// Variants of the closed-form fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct FitOptions {
    /// Estimate the scale (Sim(3)); otherwise `s = 1` (SE(3), Umeyama's rigid case).
    pub with_scale: bool,
    /// Accept rank-1 (collinear) configurations and return one of the equally good rotations
    /// (for trajectory alignment, where the free rotation about the line changes no residual).
    pub allow_collinear: bool,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self { with_scale: true, allow_collinear: false }
    }
}

/// Closed-form `(s, R, t)` from the weighted cross-covariance `cov = E[(b - mu_b)(a - mu_a)^T]`,
/// the source variance and both means.
pub(crate) fn fit_from_moments(
    cov: &Matrix3<f64>,
    var_src: f64,
    mu_src: &Vector3<f64>,
    mu_dst: &Vector3<f64>,
    opts: FitOptions,
) -> Result<Sim3, FitFailure> {
    let svd = cov.svd(true, true);
    let (u, v_t) = match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => (u, v_t),
        _ => return Err(FitFailure::Numerical),
    };
    // Singular values come unsorted from nalgebra; sort descending to find the smallest.
    let sv = svd.singular_values;
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| sv[b].total_cmp(&sv[a]));
    let rank_one = sv[order[1]].is_nan() || sv[order[1]] <= 1e-12 * sv[order[0]].max(1e-300);
    if !opts.allow_collinear && rank_one {
        return Err(FitFailure::Collinear);
    }
    let mut d = Matrix3::identity();
    if u.determinant() * v_t.determinant() < 0.0 {
        d[(order[2], order[2])] = -1.0;
    }
    let r = u * d * v_t;
    let trace_ds: f64 = (0..3).map(|k| d[(k, k)] * sv[k]).sum();
    let scale = if opts.with_scale { trace_ds / var_src } else { 1.0 };
    let rotation = Rotation3::from_matrix_unchecked(r);
    let translation = mu_dst - rotation * mu_src * scale;
    if !(scale.is_finite() && scale > 0.0 && translation.iter().all(|v| v.is_finite())) {
        return Err(FitFailure::Numerical);
    }
    Ok(Sim3 { scale, rotation, translation })
}

/// Checks `weights` (when given) against `n` points: same length, finite, non-negative.
pub(crate) fn check_weights(n: usize, weights: Option<&[f64]>) -> ToolResult<()> {
    if let Some(w) = weights {
        if w.len() != n {
            return Err(ToolError::shape(format!("{n} points but {} weights", w.len())));
        }
        if let Some((i, v)) = w.iter().enumerate().find(|(_, v)| !(v.is_finite() && **v >= 0.0)) {
            return Err(ToolError::value(format!("weight {i} is {v}; weights must be finite and >= 0")));
        }
    }
    Ok(())
}

/// Finds `T = (s, R, t)` minimising `sum_i w_i |dst_i - (s R src_i + t)|^2`.
///
/// `weights` must be non-negative with a positive sum; `None` means equal weights. At least
/// three points with positive weight, not all collinear, are required.
pub fn umeyama_sim3(src: &[Vector3<f64>], dst: &[Vector3<f64>], weights: Option<&[f64]>) -> ToolResult<Sim3> {
    let n = src.len();
    if dst.len() != n {
        return Err(ToolError::shape(format!("src has {n} points but dst has {}", dst.len())));
    }
    check_weights(n, weights)?;
    let weight = |i: usize| weights.map_or(1.0, |w| w[i]);
    fit_sim3_indexed(src, dst, 0..n, weight).map_err(|e| {
        let support = (0..n).filter(|&i| weight(i) > 0.0).count();
        e.to_error(support)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn apply_all(t: &Sim3, pts: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        pts.iter().map(|p| t.apply(p)).collect()
    }

    proptest! {
        #[test]
        fn recovers_random_sim3(
            s in 0.2f64..5.0,
            q in prop::array::uniform4(-1.0f64..1.0),
            t in prop::array::uniform3(-10.0f64..10.0),
            pts in prop::collection::vec(prop::array::uniform3(-5.0f64..5.0), 4..60),
        ) {
            prop_assume!(q.iter().map(|v| v * v).sum::<f64>() > 0.05);
            let truth = Sim3::from_params(s, q, t).unwrap();
            let src: Vec<Vector3<f64>> = pts.iter().map(|p| Vector3::from(*p)).collect();
            // skip near-collinear samples: the fit is undetermined there by design
            let c = src.iter().sum::<Vector3<f64>>() / src.len() as f64;
            let cov = src.iter().fold(Matrix3::zeros(), |acc, p| acc + (p - c) * (p - c).transpose());
            let ev = cov.symmetric_eigenvalues();
            let mut ev: Vec<f64> = ev.iter().copied().collect();
            ev.sort_by(f64::total_cmp);
            prop_assume!(ev[1] > 1e-2 * ev[2]);
            let dst = apply_all(&truth, &src);
            let fit = umeyama_sim3(&src, &dst, None).unwrap();
            prop_assert!((fit.matrix() - truth.matrix()).abs().max() < 1e-9 * (1.0 + s));
        }
    }

    #[test]
    fn weights_ignore_zero_weighted_outlier() {
        let truth = Sim3::from_params(2.0, [0.0, 0.38, 0.0, 0.92], [1.0, 2.0, 3.0]).unwrap();
        let src = vec![
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(3.0, 3.0, 3.0),
        ];
        let mut dst = apply_all(&truth, &src);
        dst[4] += Vector3::new(50.0, -20.0, 7.0);
        let w = [1.0, 0.5, 2.0, 1.0, 0.0];
        let fit = umeyama_sim3(&src, &dst, Some(&w)).unwrap();
        assert!((fit.matrix() - truth.matrix()).abs().max() < 1e-9);
    }

    #[test]
    fn indexed_fit_matches_fit_on_the_subset() {
        let truth = Sim3::from_params(0.7, [0.3, 0.1, -0.2, 0.9], [0.5, -1.0, 2.0]).unwrap();
        let src: Vec<Vector3<f64>> = (0..20)
            .map(|i| Vector3::new((i as f64).sin() * 3.0, (i as f64 * 0.7).cos(), i as f64 * 0.1))
            .collect();
        let mut dst = apply_all(&truth, &src);
        for d in dst.iter_mut().skip(10) {
            *d += Vector3::new(5.0, 1.0, -3.0);
        }
        let fit = fit_sim3_indexed(&src, &dst, 0..10, |_| 1.0).unwrap();
        assert!((fit.matrix() - truth.matrix()).abs().max() < 1e-9);
    }

    #[test]
    fn rejects_degenerate_and_bad_input() {
        let line: Vec<Vector3<f64>> = (0..5).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        assert!(matches!(umeyama_sim3(&line, &line, None), Err(ToolError::Degenerate(_))));
        let two = &line[..2];
        assert!(matches!(umeyama_sim3(two, two, None), Err(ToolError::Degenerate(_))));
        assert!(matches!(umeyama_sim3(&line, two, None), Err(ToolError::Shape(_))));
        let w = [1.0, -1.0, 1.0, 1.0, 1.0];
        assert!(matches!(umeyama_sim3(&line, &line, Some(&w)), Err(ToolError::Value(_))));
    }
}
