//! Bindings of `crate::mapping`: the `GlobalMap` class and its `LocalWindow`.

use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, Ix2, PyArray2, PyArray3};
use pyo3::prelude::*;
use pyo3::types::PyBytes;

use crate::error::ToolError;
use crate::mapping::{
    FloorDisk, FloorValues, GlobalMap, LocalWindow, PixelFrame, Semantics, TileKey, MAX_CELL_INDEX,
};
use crate::py::arrays::{array, bools, data, floats};
use crate::py::outcomes::{PyIntegrateStats, PyPlanOutcome};
use crate::py::params::{PyMapParams, PyPlanParams};

/// A fixed-size world-aligned window of the map (row from z, column from x, 0.05 m cells by
/// default); window cell `(i, j)` is global cell `origin + (i, j)`. Layers are returned as new
/// numpy arrays of shape (size, size).
#[pyclass(name = "LocalWindow", module = "rust_tools._core", frozen)]
pub struct PyLocalWindow {
    pub inner: LocalWindow,
    pub resolution_m: f64,
}

fn grid<'py, T: numpy::Element + Copy>(py: Python<'py>, size: usize, v: &[T]) -> Bound<'py, PyArray2<T>> {
    Array2::from_shape_vec((size, size), v.to_vec()).expect("window layers are size x size").into_pyarray(py)
}

#[pymethods]
impl PyLocalWindow {
    /// Side of the window in cells.
    #[getter]
    fn size(&self) -> usize {
        self.inner.size
    }
    /// Global cell `(row, col)` of window cell (0, 0).
    #[getter]
    fn origin_cell(&self) -> (i64, i64) {
        self.inner.origin
    }
    /// Cell side in metres.
    #[getter]
    fn resolution_m(&self) -> f64 {
        self.resolution_m
    }
    /// float32: traversability evidence (confidence-weighted ground points).
    #[getter]
    fn traversability<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        grid(py, self.inner.size, &self.inner.trav)
    }
    /// float32: occupancy log-odds (eq. log_odds_update).
    #[getter]
    fn occupancy_logodds<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        grid(py, self.inner.size, &self.inner.occ)
    }
    /// bool: occupied (log-odds above the map's `occ_threshold_logodds`).
    #[getter]
    fn occupied<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<bool>> {
        grid(py, self.inner.size, &self.inner.occupied())
    }
    /// bool: navigable (traversability evidence and not occupied).
    #[getter]
    fn navigable<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<bool>> {
        grid(py, self.inner.size, &self.inner.navigable())
    }
    /// bool: observed at least once (False = unknown).
    #[getter]
    fn known<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<bool>> {
        grid(py, self.inner.size, &self.inner.known())
    }
    /// uint32: number of frames that observed each cell.
    #[getter]
    fn count<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<u32>> {
        grid(py, self.inner.size, &self.inner.count)
    }
    /// float32: fused semantic value.
    #[getter]
    fn value<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        grid(py, self.inner.size, &self.inner.value)
    }
    /// float32: accumulated confidence of the value.
    #[getter]
    fn value_confidence<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        grid(py, self.inner.size, &self.inner.value_conf)
    }
    /// float32 (size, size, D) unit features, or None when the window was taken without them.
    #[getter]
    fn features<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray3<f32>>> {
        let (s, d) = (self.inner.size, self.inner.feature_dim);
        (d > 0).then(|| {
            Array3::from_shape_vec((s, s, d), self.inner.feature.clone()).expect("s*s*d").into_pyarray(py)
        })
    }
    /// Window cell `(row, col)` of world `(x, z)` metres (eq. gtm_project_app), or None outside.
    fn world_to_window(&self, x: f64, z: f64) -> Option<(usize, usize)> {
        crate::planning::step::window_cell(&self.inner, self.resolution_m, [x, z])
    }
    /// World `(x, z)` metres of the centre of window cell `(row, col)` (eq. gtm_unproject_app).
    fn window_to_world(&self, row: usize, col: usize) -> (f64, f64) {
        let p = crate::planning::step::cell_xz(&self.inner, self.resolution_m, (row, col));
        (p[0], p[1])
    }
    /// Fractional window `(row, col)` of world `(x, z)` metres, `(z / r - origin_row, x / r -
    /// origin_col)`: cell centres are whole numbers; not bounded to the window.
    fn world_to_window_float(&self, x: f64, z: f64) -> (f64, f64) {
        let (r, o) = (self.resolution_m, self.inner.origin);
        (z / r - o.0 as f64, x / r - o.1 as f64)
    }
    /// World `(x, z)` metres of the centres of window cells `cells` (int64 (N, 2) of (row, col),
    /// as `np.argwhere` gives them; not bounded to the window): float64 (N, 2).
    fn window_to_world_array<'py>(
        &self,
        py: Python<'py>,
        cells: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let c = array::<i64, Ix2>("cells", "int64", cells)?;
        let v = c.as_array();
        if v.ncols() != 2 {
            return Err(ToolError::shape(format!("cells must have shape (N, 2), got {:?}", v.shape())).into());
        }
        let (r, o) = (self.resolution_m, self.inner.origin);
        let xz = Array2::from_shape_fn((v.nrows(), 2), |(i, k)| {
            let (origin, cell) = if k == 0 { (o.1, v[[i, 1]]) } else { (o.0, v[[i, 0]]) };
            origin.saturating_add(cell) as f64 * r
        });
        Ok(xz.into_pyarray(py))
    }
}

/// The unbounded world-aligned Global Top-Down Map (paper §Global BEV map), in tiles.
#[pyclass(name = "GlobalMap", module = "rust_tools._core")]
pub struct PyGlobalMap {
    pub inner: GlobalMap,
    /// The parameters it was made with (`inner` holds their core form).
    params: PyMapParams,
    /// Window buffers reused by `plan`, so a step allocates (and page-faults) nothing.
    scratch: LocalWindow,
}

fn key_bytes(
    py: Python<'_>,
    tiles: Vec<(TileKey, [u8; 32], Vec<u8>)>,
) -> Vec<((i32, i32), String, Bound<'_, PyBytes>)> {
    tiles
        .into_iter()
        .map(|(k, h, b)| (k, h.iter().map(|x| format!("{x:02x}")).collect::<String>(), PyBytes::new(py, &b)))
        .collect()
}

fn parse_hash(s: &str) -> Result<[u8; 32], ToolError> {
    let bad = || ToolError::Snapshot(format!("hash {s:?} is not 64 hex digits"));
    if s.len() != 64 || !s.is_ascii() {
        return Err(bad());
    }
    let mut out = [0u8; 32];
    for (i, o) in out.iter_mut().enumerate() {
        *o = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).map_err(|_| bad())?;
    }
    Ok(out)
}

#[pymethods]
impl PyGlobalMap {
    /// `GlobalMap(params)`: an empty map with `params` (`MapParams`, built by
    /// `graph.config.MappingConfig.map_params()`).
    #[new]
    fn new(params: &PyMapParams) -> PyResult<Self> {
        Ok(Self { inner: GlobalMap::new(params.core())?, params: *params, scratch: LocalWindow::default() })
    }

    /// The map's parameters.
    #[getter]
    fn params(&self) -> PyMapParams {
        self.params
    }
    #[getter]
    fn resolution_m(&self) -> f32 {
        self.inner.params().resolution_m
    }
    #[getter]
    fn tile_size(&self) -> usize {
        self.inner.params().tile_size
    }
    #[getter]
    fn feature_dim(&self) -> usize {
        self.inner.params().feature_dim
    }
    /// Number of allocated tiles.
    #[getter]
    fn tile_count(&self) -> usize {
        self.inner.tile_count()
    }
    /// `(min_x, min_z, max_x, max_z)` metres covered by allocated tiles, or None when empty.
    #[getter]
    fn bounds(&self) -> Option<(f64, f64, f64, f64)> {
        self.inner.bounds()
    }

    /// Fuses one frame of world points; returns counts of ground / obstacle / ignored points and
    /// updated cells. `points_world`: (N, 3) float32/float64 world frame (y up, metres);
    /// `confidence`: (N,) >= 0; `floor_y`: floor height the bands are measured from; `values`:
    /// (N,) semantic values; `features`: (N, D). GIL released.
    #[pyo3(signature = (points_world, confidence, floor_y, values = None, features = None))]
    fn integrate<'py>(
        &mut self,
        py: Python<'py>,
        points_world: &Bound<'py, PyAny>,
        confidence: &Bound<'py, PyAny>,
        floor_y: f32,
        values: Option<&Bound<'py, PyAny>>,
        features: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<PyIntegrateStats> {
        let (pts, ps) = floats("points_world", points_world, 2)?;
        if ps[1] != 3 {
            return Err(ToolError::shape(format!("points_world must have shape (N, 3), got {ps:?}")).into());
        }
        if ps[0] == 0 {
            return Err(ToolError::shape("points_world is empty").into());
        }
        let (conf, cs) = floats("confidence", confidence, 1)?;
        if cs[0] != ps[0] {
            return Err(ToolError::shape(format!("{} points but {} confidences", ps[0], cs[0])).into());
        }
        let vals = values.map(|v| floats("values", v, 1)).transpose()?;
        let feats = features.map(|f| floats("features", f, 2)).transpose()?;
        if let Some((_, fs)) = &feats {
            if fs[1] != self.inner.params().feature_dim {
                return Err(ToolError::shape(format!(
                    "features must have shape (N, {}), got {fs:?}",
                    self.inner.params().feature_dim
                ))
                .into());
            }
        }
        if let Some((_, vs)) = &vals {
            if vs[0] != ps[0] {
                return Err(ToolError::shape(format!("{} points but {} values", ps[0], vs[0])).into());
            }
        }
        let (pts, conf) = (pts.data(), conf.data());
        let vals = vals.as_ref().map(|(v, _)| v.data());
        let feats = feats.as_ref().map(|(f, _)| f.data());
        let map = &mut self.inner;
        let stats = super::detach(py, || {
            let sem = Semantics { values: vals.as_deref(), features: feats.as_deref() };
            map.integrate_flat(&pts, &conf, floor_y, sem)
        })?;
        Ok(stats.into())
    }

    /// Selects and fuses one frame given on its pixel grid (`GlobalMap::integrate_pixels`):
    /// `points_world` (..., 3) float32/float64 world frame (y up, metres; NaN allowed where not
    /// selected), `confidence` (...) >= 0 and `select` (...) bool over the same pixel grid (any
    /// leading shape, e.g. (H, W)). The selected pixels' points are fused in row-major order;
    /// with `values`, `value_confidence` (...) float and `floor` (...) bool (all three or none),
    /// floor pixels carry their value with weight `max(confidence * value_confidence, 1e-3)` and
    /// other selected pixels value 0 with weight `max(confidence, 1e-3)`. `floor_disk =
    /// (center_x_m, center_z_m, radius_cells, confidence)` then adds a floor point at height
    /// `floor_y` on every cell centre within `radius_cells` cells of the centre (value 0).
    /// `ray_origin`, the camera centre's world (x, y, z): the selected pixels then cast
    /// free-space rays (`GlobalMap::integrate_flat_rays`), the disk does not, and with
    /// `range_sigma_rel` > 0 (the relative standard deviation of the frame's range error, at most
    /// 0.3) each obstacle cell's evidence is spread along its ray over that error.
    /// Returns the counts of `integrate`. GIL released.
    #[pyo3(signature = (points_world, confidence, select, floor_y, values = None, value_confidence = None,
                        floor = None, floor_disk = None, ray_origin = None, range_sigma_rel = 0.0))]
    #[allow(clippy::too_many_arguments)]
    fn integrate_pixels<'py>(
        &mut self,
        py: Python<'py>,
        points_world: &Bound<'py, PyAny>,
        confidence: &Bound<'py, PyAny>,
        select: &Bound<'py, PyAny>,
        floor_y: f32,
        values: Option<&Bound<'py, PyAny>>,
        value_confidence: Option<&Bound<'py, PyAny>>,
        floor: Option<&Bound<'py, PyAny>>,
        floor_disk: Option<(f64, f64, u32, f32)>,
        ray_origin: Option<(f32, f32, f32)>,
        range_sigma_rel: f32,
    ) -> PyResult<PyIntegrateStats> {
        let (sel, grid_shape) = bools("select", select)?;
        let (pts, ps) = floats("points_world", points_world, grid_shape.len() + 1)?;
        if ps[..ps.len() - 1] != grid_shape[..] || ps[ps.len() - 1] != 3 {
            return Err(ToolError::shape(format!(
                "points_world must have shape {grid_shape:?} + [3] to match select, got {ps:?}"
            ))
            .into());
        }
        let (conf, cs) = floats("confidence", confidence, grid_shape.len())?;
        if cs != grid_shape {
            return Err(
                ToolError::shape(format!("confidence has shape {cs:?}, select {grid_shape:?}")).into()
            );
        }
        let semantics = match (values, value_confidence, floor) {
            (None, None, None) => None,
            (Some(v), Some(vc), Some(f)) => {
                let (v, vs) = floats("values", v, grid_shape.len())?;
                let (vc, vcs) = floats("value_confidence", vc, grid_shape.len())?;
                let (f, fs) = bools("floor", f)?;
                if vs != grid_shape || vcs != grid_shape || fs != grid_shape {
                    return Err(ToolError::shape(format!(
                        "values {vs:?}, value_confidence {vcs:?} and floor {fs:?} must match select {grid_shape:?}"
                    ))
                    .into());
                }
                Some((v, vc, f))
            }
            _ => {
                return Err(ToolError::value(
                    "values, value_confidence and floor go together: give all or none",
                )
                .into())
            }
        };
        let disk = floor_disk.map(|(x, z, radius_cells, confidence)| FloorDisk {
            center_xz: [x as f32, z as f32],
            radius_cells,
            confidence,
        });
        let (pts, conf, sel) = (pts.data(), conf.data(), data(&sel));
        let sem = semantics.as_ref().map(|(v, vc, f)| (v.data(), vc.data(), data(f)));
        let map = &mut self.inner;
        let stats = super::detach(py, || {
            let floor_values =
                sem.as_ref().map(|(v, vc, f)| FloorValues { values: v, confidence: vc, floor: f });
            let frame = PixelFrame {
                points_xyz: &pts,
                confidence: &conf,
                select: &sel,
                floor_values,
                origin: ray_origin.map(|(x, y, z)| [x, y, z]),
                range_sigma_rel,
            };
            map.integrate_pixels(frame, floor_y, disk)
        })?;
        Ok(stats.into())
    }

    /// Occupancy evidence along a forward motion from `start_xz` (world metres) with heading
    /// `yaw_rad` (Habitat: about +y, yaw 0 faces -z) that did not move: the strip of half-width
    /// `half_width_m` between `near_m` and `far_m` ahead gets `logodds`. Returns cells marked.
    #[pyo3(signature = (start_xz, yaw_rad, *, near_m, far_m, half_width_m, logodds))]
    fn mark_blocked_motion(
        &mut self,
        start_xz: (f64, f64),
        yaw_rad: f64,
        near_m: f64,
        far_m: f64,
        half_width_m: f64,
        logodds: f32,
    ) -> PyResult<usize> {
        Ok(self.inner.mark_blocked_motion(
            [start_xz.0, start_xz.1],
            yaw_rad,
            near_m,
            far_m,
            half_width_m,
            logodds,
        )?)
    }

    /// Multiplies the semantic value and the value/feature confidences by `factor` in [0, 1]
    /// (new sub-instruction); geometry and exploration are untouched.
    fn attenuate_semantics(&mut self, factor: f32) -> PyResult<()> {
        Ok(self.inner.attenuate_semantics(factor)?)
    }

    /// The `size x size` window centred on the global cell of `center_xz` (world metres);
    /// `with_features` also copies the D-dim features. GIL released.
    #[pyo3(signature = (center_xz, size, with_features = false))]
    fn local_window(
        &self,
        py: Python<'_>,
        center_xz: (f64, f64),
        size: usize,
        with_features: bool,
    ) -> PyResult<PyLocalWindow> {
        if !(center_xz.0.is_finite() && center_xz.1.is_finite()) {
            return Err(ToolError::value("center_xz must be finite").into());
        }
        if size == 0 || size > 8192 {
            return Err(ToolError::value(format!("size must be in [1, 8192], got {size}")).into());
        }
        let map = &self.inner;
        let center = cell_of(map, center_xz, "center_xz")?;
        let mut win = LocalWindow::default();
        super::detach(py, || map.fill_window(center, size, with_features, &mut win));
        Ok(PyLocalWindow { inner: win, resolution_m: map.params().resolution_m as f64 })
    }

    /// Global cell `(row, col)` = `(round(z / r), round(x / r))` of world `(x, z)` metres.
    fn world_to_cell(&self, x: f64, z: f64) -> PyResult<(i64, i64)> {
        if !(x.is_finite() && z.is_finite()) {
            return Err(ToolError::value("x and z must be finite").into());
        }
        cell_of(&self.inner, (x, z), "(x, z)")
    }

    /// World `(x, z)` metres of the centre of global cell `(row, col)`.
    fn cell_to_world(&self, row: i64, col: i64) -> (f64, f64) {
        self.inner.cell_to_world(row, col)
    }

    /// Tiles changed since the previous call as `[((tile_row, tile_col), blake3_hex, bytes)]`,
    /// sorted by key; bytes follow the documented little-endian tile layout, version 1.
    fn snapshot_changed<'py>(&mut self, py: Python<'py>) -> Vec<((i32, i32), String, Bound<'py, PyBytes>)> {
        let tiles = self.inner.snapshot_changed();
        key_bytes(py, tiles)
    }

    /// Every tile as `[((tile_row, tile_col), blake3_hex, bytes)]`, sorted by key.
    fn snapshot_all<'py>(&self, py: Python<'py>) -> Vec<((i32, i32), String, Bound<'py, PyBytes>)> {
        key_bytes(py, self.inner.snapshot_all())
    }

    /// Restores `[(key, blake3_hex, bytes)]`; with `replace` the map first drops all tiles.
    /// Raises SnapshotError (and changes nothing) on a hash mismatch or corrupt bytes.
    #[pyo3(signature = (tiles, replace = true))]
    fn restore(&mut self, tiles: Vec<((i32, i32), String, Vec<u8>)>, replace: bool) -> PyResult<()> {
        let parsed: Vec<(TileKey, [u8; 32], &[u8])> = tiles
            .iter()
            .map(|(k, h, b)| parse_hash(h).map(|h| (*k, h, b.as_slice())))
            .collect::<Result<_, _>>()?;
        Ok(self.inner.restore(&parsed, replace)?)
    }

    /// One planning step straight on the map with `params` (`PlanParams`; the cell size is the
    /// map's): the `params.window_cells` window around the agent (without a feature copy; SLIC
    /// reads features from the tiles for the region's bounding box only, into reused buffers),
    /// then the same as `plan_step`. Returns its `PlanOutcome`; the (S, S) arrays region /
    /// labels / distance_m only with `with_grids` (else None).
    #[pyo3(signature = (agent_xz, yaw_rad, params, previous = None, history = Vec::new(), *, with_grids = false))]
    #[allow(clippy::too_many_arguments, clippy::type_complexity)]
    fn plan(
        &mut self,
        py: Python<'_>,
        agent_xz: (f64, f64),
        yaw_rad: f64,
        params: &PyPlanParams,
        previous: Option<((f64, f64), bool)>,
        history: Vec<((f64, f64), (f64, f64))>,
        with_grids: bool,
    ) -> PyResult<PyPlanOutcome> {
        use crate::planning::step::{plan_step_with, FeatureSource};
        if !(agent_xz.0.is_finite() && agent_xz.1.is_finite()) {
            return Err(ToolError::value("agent_xz must be finite").into());
        }
        let window_cells = params.window_cells;
        let params = params.core(self.inner.params().resolution_m as f64);
        let prev = previous.map(|((x, z), failed)| ([x, z], failed));
        let hist: Vec<([f64; 2], [f64; 2])> = history.iter().map(|(a, b)| ([a.0, a.1], [b.0, b.1])).collect();
        let (map, win) = (&self.inner, &mut self.scratch);
        let center = cell_of(map, agent_xz, "agent_xz")?;
        let out = super::detach(py, || {
            map.fill_window(center, window_cells, false, win);
            let src =
                if map.params().feature_dim > 0 { FeatureSource::Map(map) } else { FeatureSource::None };
            plan_step_with(win, src, [agent_xz.0, agent_xz.1], yaw_rad, prev, &hist, &params)
        })?;
        Ok(PyPlanOutcome::new(out, window_cells, with_grids))
    }

    fn __repr__(&self) -> String {
        let p = self.inner.params();
        format!(
            "GlobalMap(resolution_m={}, tile_size={}, feature_dim={}, tiles={})",
            p.resolution_m,
            p.tile_size,
            p.feature_dim,
            self.inner.tile_count()
        )
    }
}

/// The map cell of world `(x, z)` metres, or a one-line error naming `what` when it has none.
fn cell_of(map: &GlobalMap, xz: (f64, f64), what: &str) -> PyResult<(i64, i64)> {
    map.world_to_cell(xz.0, xz.1).ok_or_else(|| {
        ToolError::value(format!(
            "{what} = ({:?}, {:?}) m lies outside the map's extent (|cell| <= {MAX_CELL_INDEX})",
            xz.0, xz.1
        ))
        .into()
    })
}

/// Inputs at least this long are hashed with the GIL released (about 0.1 ms of work); shorter
/// ones keep it, since handing the GIL to another thread costs more than they take.
const HASH_DETACH_BYTES: usize = 256 * 1024;

/// Hex BLAKE3-256 of `data` (64 lowercase hex digits): the content address of map tiles and of
/// every blob in the checkpoint store. GIL released for inputs of 256 KiB or more.
#[pyfunction]
fn blake3_hex(py: Python<'_>, data: &[u8]) -> String {
    let h = if data.len() >= HASH_DETACH_BYTES {
        super::detach(py, || GlobalMap::hash_bytes(data))
    } else {
        GlobalMap::hash_bytes(data)
    };
    h.iter().map(|x| format!("{x:02x}")).collect()
}

/// Registers the mapping classes and functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyGlobalMap>()?;
    m.add_class::<PyLocalWindow>()?;
    m.add_function(wrap_pyfunction!(blake3_hex, m)?)?;
    Ok(())
}
