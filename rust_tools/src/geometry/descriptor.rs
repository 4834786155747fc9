//! Dense hand-crafted descriptor: the embedded stand-in for CleanDIFT features (graph/README.md §5).
//!
//! Every output vector describes the neighbourhood of one pixel with colour and texture
//! statistics at two scales, computed in O(1) per pixel from integral images:
//!
//! * fine block, a `(2r+1)^2` window: a constant bias entry, mean intensity, two opponent
//!   colours, intensity standard deviation, and an 8-bin histogram of signed gradient orientation
//!   (magnitude weighted);
//! * coarse block, the four `(2r+1)^2` quadrant windows around the pixel (offset by `r`): mean
//!   intensity and opponent colours plus the orientation histogram of each quadrant, which gives
//!   the descriptor a little spatial layout, as the 2x2 cells of SIFT do.
//!
//! Values are centred so that a flat patch has a zero texture block (a uniform histogram minus
//! `1/8`, damped by a contrast factor) and mid grey a zero colour block; the bias entry keeps
//! brightness visible after normalisation (without it a dark and a light flat patch would point
//! the same way). The vector is then L2-normalised, so the cosine similarity of two descriptors
//! is their dot product (paper eq. app_semantic_similarity).

use ndarray::{Array3, ArrayView3};

use crate::error::{ToolError, ToolResult};

/// Orientation bins of the gradient histograms.
pub const ORIENTATION_BINS: usize = 8;
/// Channels kept in integral images: intensity, two opponent colours, intensity squared, bins.
const CHANNELS: usize = 4 + ORIENTATION_BINS;
/// Length of one descriptor: fine block (bias + 3 colour + std + 8) and four coarse cells (3 + 8 each).
pub const DESCRIPTOR_DIM: usize = FINE_DIM + 4 * (3 + ORIENTATION_BINS);
const FINE_DIM: usize = 5 + ORIENTATION_BINS;

/// The constant entry of every descriptor (before normalisation).
const BIAS: f64 = 0.5;

/// Weight of colour entries relative to the texture entries.
const COLOUR_WEIGHT: f64 = 2.0;
/// Gradient magnitude (intensity units per pixel) at which the texture block reaches half weight.
const CONTRAST_HALF: f64 = 0.02;

/// Parameters of [`dense_descriptor`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DescriptorParams {
    /// Output grid step in pixels (1 = one descriptor per pixel).
    pub stride: usize,
    /// Half-size `r` of the fine window, pixels.
    pub radius: usize,
}

impl Default for DescriptorParams {
    fn default() -> Self {
        Self { stride: 1, radius: 4 }
    }
}

/// Row or column in pixels of grid index `i` for `stride` over a length `n` axis.
pub fn grid_coordinate(i: usize, stride: usize, n: usize) -> usize {
    (i * stride + stride / 2).min(n - 1)
}

/// Integral images, `(h + 1) x (w + 1)` pixels with the channels of a pixel contiguous.
struct Integral {
    w1: usize,
    data: Vec<f64>,
}

type Sums = [f64; CHANNELS];

impl Integral {
    fn new(rgb: &ArrayView3<'_, u8>) -> Self {
        let (h, w) = (rgb.shape()[0], rgb.shape()[1]);
        let (h1, w1) = (h + 1, w + 1);
        let mut data = vec![0.0f64; h1 * w1 * CHANNELS];
        // per-pixel values first (stored at (y+1, x+1)), then cumulative sums in place
        let mut intensity = vec![0.0f64; h * w];
        for y in 0..h {
            for x in 0..w {
                let r = f64::from(rgb[[y, x, 0]]) / 255.0;
                let g = f64::from(rgb[[y, x, 1]]) / 255.0;
                let b = f64::from(rgb[[y, x, 2]]) / 255.0;
                let i = (r + g + b) / 3.0;
                intensity[y * w + x] = i;
                let at = ((y + 1) * w1 + (x + 1)) * CHANNELS;
                data[at] = i - 0.5;
                data[at + 1] = (r - g) / 2.0;
                data[at + 2] = (r + g - 2.0 * b) / 4.0;
                data[at + 3] = i * i;
            }
        }
        let step = std::f64::consts::TAU / ORIENTATION_BINS as f64;
        for y in 0..h {
            for x in 0..w {
                let ix = |xx: usize| intensity[y * w + xx];
                let iy = |yy: usize| intensity[yy * w + x];
                let gx = (ix((x + 1).min(w - 1)) - ix(x.saturating_sub(1))) / 2.0;
                let gy = (iy((y + 1).min(h - 1)) - iy(y.saturating_sub(1))) / 2.0;
                let mag = (gx * gx + gy * gy).sqrt();
                if mag <= 0.0 {
                    continue;
                }
                let angle = gy.atan2(gx).rem_euclid(std::f64::consts::TAU) / step;
                let lo = angle.floor();
                let frac = angle - lo;
                let b0 = (lo as usize) % ORIENTATION_BINS;
                let b1 = (b0 + 1) % ORIENTATION_BINS;
                let at = ((y + 1) * w1 + (x + 1)) * CHANNELS;
                data[at + 4 + b0] += mag * (1.0 - frac);
                data[at + 4 + b1] += mag * frac;
            }
        }
        let mut row = [0.0f64; CHANNELS];
        for y in 1..h1 {
            row.iter_mut().for_each(|v| *v = 0.0);
            for x in 1..w1 {
                let at = (y * w1 + x) * CHANNELS;
                let up = ((y - 1) * w1 + x) * CHANNELS;
                for c in 0..CHANNELS {
                    row[c] += data[at + c];
                    data[at + c] = row[c] + data[up + c];
                }
            }
        }
        Self { w1, data }
    }

    /// Sums of every channel over `win`.
    #[inline]
    fn sums(&self, win: Window) -> Sums {
        let at = |y: usize, x: usize| (y * self.w1 + x) * CHANNELS;
        let (a, b, c, d) = (at(win.y1, win.x1), at(win.y0, win.x1), at(win.y1, win.x0), at(win.y0, win.x0));
        let mut out = [0.0f64; CHANNELS];
        for (k, o) in out.iter_mut().enumerate() {
            *o = self.data[a + k] - self.data[b + k] - self.data[c + k] + self.data[d + k];
        }
        out
    }
}

/// A clipped window and its pixel count.
#[derive(Clone, Copy)]
struct Window {
    y0: usize,
    y1: usize,
    x0: usize,
    x1: usize,
    area: f64,
}

impl Window {
    fn around(cy: isize, cx: isize, r: isize, h: usize, w: usize) -> Self {
        let clip = |v: isize, n: usize| v.clamp(0, n as isize) as usize;
        let (y0, y1) = (clip(cy - r, h), clip(cy + r + 1, h));
        let (x0, x1) = (clip(cx - r, w), clip(cx + r + 1, w));
        // windows centred outside the image collapse onto its border row or column
        let (y0, y1) = if y1 > y0 { (y0, y1) } else { (y0.min(h - 1), y0.min(h - 1) + 1) };
        let (x0, x1) = if x1 > x0 { (x0, x1) } else { (x0.min(w - 1), x0.min(w - 1) + 1) };
        Self { y0, y1, x0, x1, area: ((y1 - y0) * (x1 - x0)) as f64 }
    }
}

/// Writes the orientation histogram of a window, centred and contrast-damped, into `out`.
fn histogram(s: &Sums, area: f64, out: &mut [f64]) {
    let bins = &s[4..4 + ORIENTATION_BINS];
    let total: f64 = bins.iter().map(|b| b.max(0.0)).sum();
    let mean_mag = total / area;
    let contrast = mean_mag / (mean_mag + CONTRAST_HALF);
    let uniform = 1.0 / ORIENTATION_BINS as f64;
    for (o, b) in out.iter_mut().zip(bins) {
        let p = if total > 0.0 { b.max(0.0) / total } else { uniform };
        *o = contrast * (p - uniform) * 2.0;
    }
}

/// Writes the mean colour (intensity - 0.5 and two opponent channels) of a window into `out`.
fn colour(s: &Sums, area: f64, out: &mut [f64]) {
    for (c, o) in out.iter_mut().enumerate().take(3) {
        *o = COLOUR_WEIGHT * s[c] / area;
    }
}

fn describe(ii: &Integral, y: usize, x: usize, r: usize, h: usize, w: usize, out: &mut [f64]) {
    let (cy, cx, ri) = (y as isize, x as isize, r as isize);
    let fine = Window::around(cy, cx, ri, h, w);
    let s = ii.sums(fine);
    out[0] = BIAS;
    colour(&s, fine.area, &mut out[1..4]);
    let mean_i = s[0] / fine.area + 0.5;
    let mean_sq = s[3] / fine.area;
    out[4] = COLOUR_WEIGHT * (mean_sq - mean_i * mean_i).max(0.0).sqrt();
    histogram(&s, fine.area, &mut out[5..FINE_DIM]);
    let mut at = FINE_DIM;
    for (dy, dx) in [(-1isize, -1isize), (-1, 1), (1, -1), (1, 1)] {
        let cell = Window::around(cy + dy * ri, cx + dx * ri, ri, h, w);
        let s = ii.sums(cell);
        colour(&s, cell.area, &mut out[at..at + 3]);
        histogram(&s, cell.area, &mut out[at + 3..at + 3 + ORIENTATION_BINS]);
        at += 3 + ORIENTATION_BINS;
    }
    let norm = out.iter().map(|v| v * v).sum::<f64>().sqrt();
    if norm > 1e-9 {
        out.iter_mut().for_each(|v| *v /= norm);
    } else {
        out.iter_mut().for_each(|v| *v = 0.0);
    }
}

/// Dense descriptors of an `(H, W, 3)` RGB image: `(ceil(H/stride), ceil(W/stride), DESCRIPTOR_DIM)`.
///
/// Grid cell `(i, j)` describes pixel `(grid_coordinate(i, stride, H), grid_coordinate(j, stride, W))`.
/// Each vector has unit L2 norm.
pub fn dense_descriptor(rgb: &ArrayView3<'_, u8>, params: DescriptorParams) -> ToolResult<Array3<f32>> {
    let shape = rgb.shape();
    if shape[2] != 3 {
        return Err(ToolError::shape(format!("rgb must have shape (H, W, 3), got {shape:?}")));
    }
    let (h, w) = (shape[0], shape[1]);
    if h == 0 || w == 0 {
        return Err(ToolError::degenerate(format!("rgb image is empty: {shape:?}")));
    }
    if params.stride == 0 || params.radius == 0 {
        return Err(ToolError::value(format!(
            "stride and radius must be >= 1, got stride={} radius={}",
            params.stride, params.radius
        )));
    }
    let ii = Integral::new(rgb);
    let (gh, gw) = (h.div_ceil(params.stride), w.div_ceil(params.stride));
    let mut flat = vec![0.0f32; gh * gw * DESCRIPTOR_DIM];
    let mut buf = [0.0f64; DESCRIPTOR_DIM];
    for i in 0..gh {
        let y = grid_coordinate(i, params.stride, h);
        for j in 0..gw {
            let x = grid_coordinate(j, params.stride, w);
            describe(&ii, y, x, params.radius, h, w, &mut buf);
            let at = (i * gw + j) * DESCRIPTOR_DIM;
            for (o, v) in flat[at..at + DESCRIPTOR_DIM].iter_mut().zip(buf.iter()) {
                *o = *v as f32;
            }
        }
    }
    Array3::from_shape_vec((gh, gw, DESCRIPTOR_DIM), flat).map_err(|e| ToolError::shape(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3 as A3;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    fn random_image(h: usize, w: usize, seed: u64) -> A3<u8> {
        let mut rng = Pcg64::seed_from_u64(seed);
        A3::from_shape_fn((h, w, 3), |_| rng.random::<u8>())
    }

    /// A textured image with smooth colour variation: a blurred random field per channel.
    fn textured(h: usize, w: usize, seed: u64) -> A3<u8> {
        let noise = random_image(h, w, seed);
        A3::from_shape_fn((h, w, 3), |(y, x, c)| {
            let mut acc = 0u32;
            let mut n = 0u32;
            for yy in y.saturating_sub(2)..(y + 3).min(h) {
                for xx in x.saturating_sub(2)..(x + 3).min(w) {
                    acc += u32::from(noise[[yy, xx, c]]);
                    n += 1;
                }
            }
            (acc / n) as u8
        })
    }

    fn dot(a: &A3<f32>, b: &A3<f32>, p: (usize, usize), q: (usize, usize)) -> f32 {
        (0..DESCRIPTOR_DIM).map(|k| a[[p.0, p.1, k]] * b[[q.0, q.1, k]]).sum()
    }

    #[test]
    fn unit_norm_or_zero() {
        let img = random_image(20, 30, 1);
        let d = dense_descriptor(&img.view(), DescriptorParams::default()).unwrap();
        assert_eq!(d.shape(), &[20, 30, DESCRIPTOR_DIM]);
        for i in 0..20 {
            for j in 0..30 {
                let n: f32 = (0..DESCRIPTOR_DIM).map(|k| d[[i, j, k]].powi(2)).sum::<f32>().sqrt();
                assert!((n - 1.0).abs() < 1e-4, "norm {n} at {i},{j}");
            }
        }
    }

    /// Indices of the texture entries (std and histograms); the rest are bias and colour.
    fn texture_indices() -> Vec<usize> {
        let mut idx: Vec<usize> = (4..FINE_DIM).collect();
        for c in 0..4 {
            let at = FINE_DIM + c * (3 + ORIENTATION_BINS) + 3;
            idx.extend(at..at + ORIENTATION_BINS);
        }
        idx
    }

    #[test]
    fn flat_patches_have_no_texture_and_keep_brightness_and_hue() {
        let flat = |r: u8, g: u8, b: u8| A3::from_shape_fn((12, 12, 3), |(_, _, c)| [r, g, b][c]);
        let desc = |img: &A3<u8>| dense_descriptor(&img.view(), DescriptorParams::default()).unwrap();
        let (dark, light, red) =
            (desc(&flat(40, 40, 40)), desc(&flat(220, 220, 220)), desc(&flat(200, 30, 30)));
        for k in texture_indices() {
            assert!(dark[[6, 6, k]].abs() < 1e-6 && red[[6, 6, k]].abs() < 1e-6, "texture entry {k}");
        }
        assert!(red[[6, 6, 2]] > 0.2, "red has a positive R-G opponent entry");
        let s = dot(&dark, &light, (6, 6), (6, 6));
        assert!(s < 0.3, "dark and light flat patches must differ, cos {s}");
        assert!(dot(&dark, &red, (6, 6), (6, 6)) < 0.8);
    }

    #[test]
    fn stride_samples_the_full_grid() {
        let img = random_image(17, 23, 2);
        let full = dense_descriptor(&img.view(), DescriptorParams { stride: 1, radius: 3 }).unwrap();
        let coarse = dense_descriptor(&img.view(), DescriptorParams { stride: 4, radius: 3 }).unwrap();
        assert_eq!(coarse.shape(), &[5, 6, DESCRIPTOR_DIM]);
        for i in 0..5 {
            for j in 0..6 {
                let (y, x) = (grid_coordinate(i, 4, 17), grid_coordinate(j, 4, 23));
                for k in 0..DESCRIPTOR_DIM {
                    assert_eq!(coarse[[i, j, k]], full[[y, x, k]]);
                }
            }
        }
    }

    #[test]
    fn translation_invariant_away_from_borders() {
        let img = textured(60, 60, 3);
        let shifted = A3::from_shape_fn((60, 60, 3), |(y, x, c)| img[[(y + 7).min(59), (x + 5).min(59), c]]);
        let a = dense_descriptor(&img.view(), DescriptorParams::default()).unwrap();
        let b = dense_descriptor(&shifted.view(), DescriptorParams::default()).unwrap();
        let s = dot(&a, &b, (30, 30), (23, 25));
        assert!(s > 0.9999, "same patch after a shift: {s}");
    }

    #[test]
    fn discriminates_different_places() {
        let img = textured(80, 80, 4);
        let d = dense_descriptor(&img.view(), DescriptorParams::default()).unwrap();
        let mut same = 0.0;
        let mut other = 0.0;
        let pts = [(15, 15), (15, 60), (60, 15), (60, 60), (40, 40)];
        for (a, p) in pts.iter().enumerate() {
            same += dot(&d, &d, *p, (p.0 + 1, p.1));
            for q in pts.iter().skip(a + 1) {
                other += dot(&d, &d, *p, *q) / 2.0;
            }
        }
        let (same, other) = (same / 5.0, other / 5.0);
        assert!(same > other + 0.3, "neighbours {same} vs distant {other}");
    }

    #[test]
    fn bad_input_is_an_error() {
        let img = A3::<u8>::zeros((4, 4, 4));
        assert!(matches!(
            dense_descriptor(&img.view(), DescriptorParams::default()),
            Err(ToolError::Shape(_))
        ));
        let empty = A3::<u8>::zeros((0, 4, 3));
        assert!(matches!(
            dense_descriptor(&empty.view(), DescriptorParams::default()),
            Err(ToolError::Degenerate(_))
        ));
        let img = A3::<u8>::zeros((4, 4, 3));
        let bad = DescriptorParams { stride: 0, radius: 1 };
        assert!(matches!(dense_descriptor(&img.view(), bad), Err(ToolError::Value(_))));
    }

    proptest! {
        #[test]
        fn any_image_gives_finite_unit_or_zero_vectors(h in 1usize..12, w in 1usize..12, seed in 0u64..1000,
                                                       stride in 1usize..4, radius in 1usize..5) {
            let img = random_image(h, w, seed);
            let d = dense_descriptor(&img.view(), DescriptorParams { stride, radius }).unwrap();
            prop_assert_eq!(d.shape(), &[h.div_ceil(stride), w.div_ceil(stride), DESCRIPTOR_DIM]);
            for v in d.lanes(ndarray::Axis(2)) {
                prop_assert!(v.iter().all(|x| x.is_finite()));
                let n: f32 = v.iter().map(|x| x * x).sum::<f32>().sqrt();
                prop_assert!(n < 1e-6 || (n - 1.0).abs() < 1e-4);
            }
        }
    }
}
