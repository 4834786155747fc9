//! Exact Euclidean distance transform (Felzenszwalb & Huttenlocher 2012): the squared distance
//! from every cell centre to the nearest feature cell centre, by two passes of the 1-D lower
//! envelope of parabolas. Used for the clearance test of eq. feasible_region.

/// Squared distance (in cells²) of each cell of a row-major `h x w` grid to the nearest cell
/// with `feature[i] == true`; `+inf` everywhere when there is no feature cell.
pub fn squared_edt(h: usize, w: usize, feature: &[bool]) -> Vec<f32> {
    assert_eq!(feature.len(), h * w, "feature mask must have h * w cells");
    let mut grid: Vec<f32> = feature.iter().map(|&f| if f { 0.0 } else { f32::INFINITY }).collect();
    let n = h.max(w);
    let mut buf = Scratch::new(n);
    // columns
    let mut col = vec![0f32; h];
    for c in 0..w {
        for r in 0..h {
            col[r] = grid[r * w + c];
        }
        buf.transform(&mut col);
        for r in 0..h {
            grid[r * w + c] = col[r];
        }
    }
    // rows
    for row in grid.chunks_exact_mut(w) {
        buf.transform(row);
    }
    grid
}

struct Scratch {
    v: Vec<usize>,
    z: Vec<f32>,
    d: Vec<f32>,
}

impl Scratch {
    fn new(n: usize) -> Self {
        Self { v: vec![0; n], z: vec![0.0; n + 1], d: vec![0.0; n] }
    }

    /// In-place 1-D transform `f(q) <- min_p (q - p)^2 + f(p)`; `+inf` entries are no parabola.
    fn transform(&mut self, f: &mut [f32]) {
        let n = f.len();
        let (v, z, d) = (&mut self.v, &mut self.z, &mut self.d);
        let mut k: isize = -1;
        for q in 0..n {
            if f[q] == f32::INFINITY {
                continue;
            }
            let fq = f[q] + (q * q) as f32;
            loop {
                if k < 0 {
                    k = 0;
                    v[0] = q;
                    z[0] = f32::NEG_INFINITY;
                    z[1] = f32::INFINITY;
                    break;
                }
                let p = v[k as usize];
                let s = (fq - (f[p] + (p * p) as f32)) / (2.0 * (q as f32 - p as f32));
                if s <= z[k as usize] {
                    k -= 1;
                    continue;
                }
                k += 1;
                v[k as usize] = q;
                z[k as usize] = s;
                z[k as usize + 1] = f32::INFINITY;
                break;
            }
        }
        if k < 0 {
            return; // no finite entry: all stay +inf
        }
        let mut j = 0usize;
        for (q, dq) in d.iter_mut().enumerate().take(n) {
            while z[j + 1] < q as f32 {
                j += 1;
            }
            let p = v[j];
            let dx = q as f32 - p as f32;
            *dq = dx * dx + f[p];
        }
        f.copy_from_slice(&d[..n]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute(h: usize, w: usize, feature: &[bool]) -> Vec<f32> {
        let pts: Vec<(usize, usize)> = (0..h * w).filter(|&i| feature[i]).map(|i| (i / w, i % w)).collect();
        (0..h * w)
            .map(|i| {
                let (r, c) = (i / w, i % w);
                pts.iter()
                    .map(|&(pr, pc)| {
                        let (dr, dc) = (r as f32 - pr as f32, c as f32 - pc as f32);
                        dr * dr + dc * dc
                    })
                    .fold(f32::INFINITY, f32::min)
            })
            .collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn equals_brute_force(h in 1usize..30, w in 1usize..30, density in 0.0f64..0.3, seed in any::<u64>()) {
            use rand::{Rng, SeedableRng};
            let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
            let feature: Vec<bool> = (0..h * w).map(|_| rng.random::<f64>() < density).collect();
            prop_assert_eq!(squared_edt(h, w, &feature), brute(h, w, &feature));
        }
    }

    #[test]
    fn empty_and_single() {
        assert!(squared_edt(3, 4, &[false; 12]).iter().all(|v| v.is_infinite()));
        let mut f = vec![false; 25];
        f[12] = true;
        let d = squared_edt(5, 5, &f);
        assert_eq!(d[0], 8.0);
        assert_eq!(d[12], 0.0);
        assert_eq!(d[14], 4.0);
    }
}
