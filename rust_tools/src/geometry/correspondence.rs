//! Semantic and geometric filtering of candidate correspondences and their weights
//! (paper eqs. app_semantic_similarity, app_semantic_filtering, app_matching_weight).

use crate::error::{ToolError, ToolResult};

/// Keeps correspondence `i` iff `gamma[i] >= tau_sem`, `conf_prev[i] >= tau_geo` and
/// `conf_cur[i] >= tau_geo` (eq. app_semantic_filtering), and weights each kept one by
/// `w_i = min(conf_prev[i], conf_cur[i]) * gamma[i]` (eq. app_matching_weight); dropped ones
/// get weight 0. `gamma` is the descriptor cosine similarity of the two ends, `conf_*` the
/// geometric (VGGT) confidences. `tau_sem > 0` keeps every weight non-negative.
pub fn filter_correspondences(
    gamma: &[f64],
    conf_prev: &[f64],
    conf_cur: &[f64],
    tau_sem: f64,
    tau_geo: f64,
) -> ToolResult<(Vec<bool>, Vec<f64>)> {
    let n = gamma.len();
    if conf_prev.len() != n || conf_cur.len() != n {
        return Err(ToolError::shape(format!(
            "gamma, conf_prev and conf_cur must have equal lengths, got {n}, {}, {}",
            conf_prev.len(),
            conf_cur.len()
        )));
    }
    if !(tau_sem.is_finite() && tau_sem > 0.0) {
        return Err(ToolError::value(format!("tau_sem must be finite and > 0, got {tau_sem}")));
    }
    if !(tau_geo.is_finite() && tau_geo >= 0.0) {
        return Err(ToolError::value(format!("tau_geo must be finite and >= 0, got {tau_geo}")));
    }
    for (name, a) in [("gamma", gamma), ("conf_prev", conf_prev), ("conf_cur", conf_cur)] {
        if let Some(i) = a.iter().position(|v| !v.is_finite()) {
            return Err(ToolError::value(format!("{name}: entry {i} is not finite ({})", a[i])));
        }
    }
    let mut keep = Vec::with_capacity(n);
    let mut weights = Vec::with_capacity(n);
    for i in 0..n {
        let k = gamma[i] >= tau_sem && conf_prev[i] >= tau_geo && conf_cur[i] >= tau_geo;
        keep.push(k);
        weights.push(if k { conf_prev[i].min(conf_cur[i]) * gamma[i] } else { 0.0 });
    }
    Ok((keep, weights))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn keeps_exactly_the_right_set_at_the_boundaries() {
        let gamma = [0.65, 0.6499, 0.9, 0.9, 0.9, 1.0];
        let cp = [0.10, 0.5, 0.0999, 0.5, 2.0, 0.3];
        let cc = [0.2, 0.5, 0.5, 0.0999, 3.0, 0.7];
        let (keep, w) = filter_correspondences(&gamma, &cp, &cc, 0.65, 0.10).unwrap();
        assert_eq!(keep, [true, false, false, false, true, true]);
        let expect = [0.10 * 0.65, 0.0, 0.0, 0.0, 2.0 * 0.9, 0.3];
        for (a, b) in w.iter().zip(expect) {
            assert!((a - b).abs() < 1e-15);
        }
    }

    proptest! {
        #[test]
        fn weights_are_zero_exactly_off_the_kept_set(
            rows in prop::collection::vec((-1.0f64..1.0, 0.0f64..3.0, 0.0f64..3.0), 0..50)
        ) {
            let g: Vec<f64> = rows.iter().map(|r| r.0).collect();
            let a: Vec<f64> = rows.iter().map(|r| r.1).collect();
            let b: Vec<f64> = rows.iter().map(|r| r.2).collect();
            let (keep, w) = filter_correspondences(&g, &a, &b, 0.65, 0.10).unwrap();
            for i in 0..rows.len() {
                prop_assert_eq!(keep[i], g[i] >= 0.65 && a[i] >= 0.10 && b[i] >= 0.10);
                prop_assert_eq!(w[i] > 0.0, keep[i]);
                prop_assert!(w[i] <= a[i].min(b[i]) + 1e-15);
            }
        }
    }

    #[test]
    fn rejects_bad_input() {
        assert!(matches!(
            filter_correspondences(&[1.0], &[1.0, 2.0], &[1.0], 0.65, 0.1),
            Err(ToolError::Shape(_))
        ));
        assert!(matches!(
            filter_correspondences(&[f64::NAN], &[1.0], &[1.0], 0.65, 0.1),
            Err(ToolError::Value(_))
        ));
        assert!(matches!(filter_correspondences(&[1.0], &[1.0], &[1.0], 0.0, 0.1), Err(ToolError::Value(_))));
    }
}
