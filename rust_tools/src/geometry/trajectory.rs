//! Trajectory accuracy (paper §Pose Estimation Accuracy Evaluation): ATE RMSE after a Sim(3)
//! alignment and the translational RTE RMSE over relative poses `delta` frames apart.

use nalgebra::Vector3;

use crate::error::{ToolError, ToolResult};
use crate::geometry::umeyama::{fit_indexed_with, FitFailure, FitOptions};
use crate::geometry::Sim3;

fn check_positions(name: &str, p: &[Vector3<f64>]) -> ToolResult<()> {
    if let Some(i) = p.iter().position(|v| !v.iter().all(|x| x.is_finite())) {
        return Err(ToolError::value(format!("{name}: position {i} is not finite")));
    }
    Ok(())
}

/// The least-squares alignment `S` with `gt_i ≈ S(est_i)` (Umeyama; `with_scale` false gives
/// a rigid alignment). A straight trajectory is accepted: the rotation about its line is then
/// one of many equally good ones.
pub fn align_trajectory(est: &[Vector3<f64>], gt: &[Vector3<f64>], with_scale: bool) -> ToolResult<Sim3> {
    let n = est.len();
    if gt.len() != n {
        return Err(ToolError::shape(format!("est has {n} positions but gt has {}", gt.len())));
    }
    if n < 2 {
        return Err(ToolError::degenerate(format!(
            "trajectory alignment needs at least 2 positions, got {n}"
        )));
    }
    check_positions("est", est)?;
    check_positions("gt", gt)?;
    let opts = FitOptions { with_scale, allow_collinear: true };
    fit_indexed_with(est, gt, 0..n, |_| 1.0, opts).map_err(|e| match e {
        FitFailure::Coincident => ToolError::degenerate("estimated positions coincide: no alignment"),
        FitFailure::Numerical => ToolError::degenerate("alignment failed (ground-truth positions coincide?)"),
        other => other.to_error(n),
    })
}

/// ATE RMSE: `sqrt(mean_i |gt_i - S(est_i)|^2)` with `S` from [`align_trajectory`]
/// (Sim(3) when `with_scale`), in the units of `gt` (metres). Returns the RMSE and `S`.
pub fn ate_rmse(est: &[Vector3<f64>], gt: &[Vector3<f64>], with_scale: bool) -> ToolResult<(f64, Sim3)> {
    let s = align_trajectory(est, gt, with_scale)?;
    let sq: f64 = est.iter().zip(gt).map(|(e, g)| (g - s.apply(e)).norm_squared()).sum();
    Ok(((sq / est.len() as f64).sqrt(), s))
}

/// Translational RTE RMSE over the pairs `(i, i + delta)`:
/// `sqrt(mean_i |R_A,i^T (p_A,i+delta - p_A,i) - R_G,i^T (g_i+delta - g_i)|^2)`, the norm of
/// the translation of the relative-pose error `(G_i^-1 G_i+delta)^-1 (A_i^-1 A_i+delta)` of
/// rigid poses. Poses are `T_cam_to_world` (or body-to-world); `A_i = S ∘ est_i` is the
/// estimate after the position alignment `S` of [`ate_rmse`] when `align`, else `est_i`.
/// Only each pose's rotation and position enter (its scale factor does not); each relative
/// displacement is expressed in the frame of pose `i`, in the units of `gt` (metres).
pub fn rte_rmse(est: &[Sim3], gt: &[Sim3], delta: usize, align: bool, with_scale: bool) -> ToolResult<f64> {
    let n = est.len();
    if gt.len() != n {
        return Err(ToolError::shape(format!("est has {n} poses but gt has {}", gt.len())));
    }
    if delta == 0 {
        return Err(ToolError::value("delta must be >= 1"));
    }
    if n <= delta {
        return Err(ToolError::degenerate(format!(
            "RTE with delta {delta} needs more than {delta} poses, got {n}"
        )));
    }
    let aligned: Vec<Sim3> = if align {
        let pe: Vec<Vector3<f64>> = est.iter().map(|p| p.translation).collect();
        let pg: Vec<Vector3<f64>> = gt.iter().map(|p| p.translation).collect();
        let s = align_trajectory(&pe, &pg, with_scale)?;
        est.iter().map(|p| s.compose(p)).collect()
    } else {
        est.to_vec()
    };
    let mut sq = 0.0;
    for i in 0..n - delta {
        let (a0, a1) = (&aligned[i], &aligned[i + delta]);
        let (g0, g1) = (&gt[i], &gt[i + delta]);
        let de = a0.rotation.inverse() * (a1.translation - a0.translation);
        let dg = g0.rotation.inverse() * (g1.translation - g0.translation);
        sq += (de - dg).norm_squared();
    }
    Ok((sq / (n - delta) as f64).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;
    use proptest::prelude::*;

    fn walk(n: usize) -> Vec<Sim3> {
        (0..n)
            .map(|i| {
                let t = i as f64 * 0.25;
                let yaw = 0.3 * (t * 0.7).sin();
                Sim3::rigid(
                    Rotation3::from_euler_angles(0.0, yaw, 0.0),
                    Vector3::new(t.sin() * 2.0, 1.25, -t),
                )
                .unwrap()
            })
            .collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]
        #[test]
        fn a_sim3_transformed_trajectory_has_zero_error(
            s in 0.2f64..5.0,
            q in prop::array::uniform4(-1.0f64..1.0),
            t in prop::array::uniform3(-10.0f64..10.0),
        ) {
            prop_assume!(q.iter().map(|v| v * v).sum::<f64>() > 0.05);
            let gt = walk(40);
            let x = Sim3::from_params(s, q, t).unwrap();
            let est: Vec<Sim3> = gt.iter().map(|p| x.compose(p)).collect();
            let pe: Vec<Vector3<f64>> = est.iter().map(|p| p.translation).collect();
            let pg: Vec<Vector3<f64>> = gt.iter().map(|p| p.translation).collect();
            let (ate, align) = ate_rmse(&pe, &pg, true).unwrap();
            prop_assert!(ate < 1e-9, "{ate}");
            prop_assert!((align.compose(&x).matrix() - Sim3::identity().matrix()).abs().max() < 1e-8);
            prop_assert!(rte_rmse(&est, &gt, 1, true, true).unwrap() < 1e-9);
        }
    }

    #[test]
    fn known_errors_are_measured() {
        let gt = walk(30);
        let pg: Vec<Vector3<f64>> = gt.iter().map(|p| p.translation).collect();
        // alternate +-0.1 m along world x: no alignment can remove it, ATE ~ 0.1
        let pe: Vec<Vector3<f64>> = pg
            .iter()
            .enumerate()
            .map(|(i, p)| p + Vector3::new(if i % 2 == 0 { 0.1 } else { -0.1 }, 0.0, 0.0))
            .collect();
        let (ate, _) = ate_rmse(&pe, &pg, true).unwrap();
        assert!((ate - 0.1).abs() < 0.01, "{ate}");
        // without alignment RTE sees the 0.2 m jump between consecutive frames exactly
        let est: Vec<Sim3> = gt.iter().zip(&pe).map(|(g, p)| Sim3::rigid(g.rotation, *p).unwrap()).collect();
        let rte = rte_rmse(&est, &gt, 1, false, true).unwrap();
        assert!((rte - 0.2).abs() < 1e-12, "{rte}");
        // a constant offset: ATE without alignment would see it, RTE never does
        let shifted: Vec<Sim3> = gt
            .iter()
            .map(|g| Sim3::rigid(g.rotation, g.translation + Vector3::new(1.0, 0.0, 0.0)).unwrap())
            .collect();
        assert!(rte_rmse(&shifted, &gt, 2, false, true).unwrap() < 1e-12);
    }

    #[test]
    fn straight_line_trajectories_align() {
        let pg: Vec<Vector3<f64>> = (0..10).map(|i| Vector3::new(0.0, 1.25, -0.25 * i as f64)).collect();
        let pe: Vec<Vector3<f64>> = pg.iter().map(|p| p * 0.5 + Vector3::new(3.0, 0.0, 0.0)).collect();
        let (ate, _) = ate_rmse(&pe, &pg, true).unwrap();
        assert!(ate < 1e-12, "{ate}");
        let (ate_rigid, _) = ate_rmse(&pe, &pg, false).unwrap();
        assert!(ate_rigid > 0.1, "without scale the halved trajectory cannot match: {ate_rigid}");
    }

    #[test]
    fn bad_input() {
        let p = vec![Vector3::zeros(); 3];
        assert!(matches!(ate_rmse(&p, &p[..2], true), Err(ToolError::Shape(_))));
        assert!(matches!(ate_rmse(&p[..1], &p[..1], true), Err(ToolError::Degenerate(_))));
        assert!(matches!(ate_rmse(&p, &p, true), Err(ToolError::Degenerate(_))));
        let poses = walk(3);
        assert!(matches!(rte_rmse(&poses, &poses, 3, true, true), Err(ToolError::Degenerate(_))));
        assert!(matches!(rte_rmse(&poses, &poses, 0, true, true), Err(ToolError::Value(_))));
    }
}
