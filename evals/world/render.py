"""MuJoCo offscreen rendering of a house: RGB and metric depth from one pass, instance segmentation.

- :func:`build_scene` turns a :class:`~evals.world.spec.HouseSpec` into MJCF text, its texture
  assets and the instance label of every geom.
- :class:`HouseRenderer` renders first-person frames from an agent pose: ``rgb`` uint8 (H, W, 3),
  ``depth`` float32 (H, W) metres along the optical axis (z-depth, not ray length), ``semantic``
  int32 (H, W) instance ids (0 = nothing) whose category and room are in ``renderer.instances``.

The scene is built directly in Habitat's frame (y up). The camera hangs in a mocap body at
``camera_height_m`` above the agent's feet and, like Habitat's and MuJoCo's cameras, looks along its
``-z`` with ``+y`` up; the agent's yaw turns it about world ``+y``. Shadows, reflections and
multisampling are off. The OpenGL backend is ``MUJOCO_GL`` (``egl`` or ``osmesa``); when unset, EGL
is probed once in a subprocess and OSMesa is used if EGL does not work.
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import math
import os
import queue
import subprocess
import sys
import threading
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np
from numpy.typing import NDArray

from evals.world.parts import RGB, Part, object_parts
from evals.world.spec import COLOURS, DOOR_HEIGHT_M, HALF_T, HouseSpec, WallPiece
from evals.world.textures import TILE_M, texture_png

#: near and far clip planes, metres
Z_NEAR_M = 0.01
Z_FAR_M = 50.0
_EXTENT = 20.0

_PROBE = (
    "import mujoco, mujoco.egl as e; c = e.GLContext(8, 8); c.make_current(); "
    "m = mujoco.MjModel.from_xml_string('<mujoco/>'); mujoco.MjrContext(m, 150); c.free()"
)


@functools.cache
def gl_backend() -> str:
    """The OpenGL backend in use: ``MUJOCO_GL`` if set, else ``egl`` if it works, else ``osmesa``."""
    chosen = os.environ.get("MUJOCO_GL", "").lower()
    if chosen not in ("egl", "osmesa"):
        if chosen:
            raise RuntimeError(
                f"MUJOCO_GL={chosen!r}: the embedded world renders offscreen with 'egl' or 'osmesa'"
            )
        env = dict(os.environ, MUJOCO_GL="egl", PYOPENGL_PLATFORM="egl")
        try:
            ok = subprocess.run(
                [sys.executable, "-c", _PROBE], env=env, capture_output=True, timeout=60
            ).returncode
        except subprocess.TimeoutExpired:
            ok = 1
        chosen = "egl" if ok == 0 else "osmesa"
        os.environ["MUJOCO_GL"] = chosen
    os.environ.setdefault("PYOPENGL_PLATFORM", chosen)
    return chosen


def _gl_context(width: int, height: int) -> Any:
    backend = gl_backend()
    if backend == "egl":
        from mujoco.egl import GLContext
    else:
        from mujoco.osmesa import GLContext
    try:
        return GLContext(width, height)
    except Exception as exc:  # the backends raise several unrelated types
        other = "osmesa" if backend == "egl" else "egl"
        raise RuntimeError(
            f"could not create a {backend} OpenGL context ({exc}); try MUJOCO_GL={other}"
        ) from exc


# ---- scene description ------------------------------------------------------------------------


@dataclass(frozen=True)
class Instance:
    """One labelled thing in the segmentation: a furniture object, or a room's wall/floor/ceiling/window."""

    id: int
    category: str
    room: int
    room_name: str
    #: ``FurnitureObject.id`` for furniture, None for the building itself
    object_id: int | None


@dataclass
class SceneBuild:
    """MJCF text, its texture files, and per geom (in model order) the instance id it belongs to."""

    xml: str
    assets: dict[str, bytes]
    geom_instance: list[int]
    instances: list[Instance]
    #: bounding sphere (x, y, z, radius) of every geom
    geom_spheres: list[tuple[float, float, float, float]]


def _fmt(values: tuple[float, ...] | list[float]) -> str:
    return " ".join(f"{v:.5g}" for v in values)


_Q_FLAT = (math.sqrt(0.5), -math.sqrt(0.5), 0.0, 0.0)  # local z -> world y (floors, ceilings)
_Q_ALONG_Z = (math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0)  # local z -> world x (walls of constant x)


def _q_yaw(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2.0), 0.0, math.sin(yaw / 2.0), 0.0)


def _q_mul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@dataclass
class _SceneWriter:
    geoms: list[str] = field(default_factory=list)
    geom_instance: list[int] = field(default_factory=list)
    instances: list[Instance] = field(default_factory=list)
    materials: dict[tuple[str, RGB, float, float], str] = field(default_factory=dict)
    #: bounding sphere (x, y, z, radius) of every geom, for view culling
    spheres: list[tuple[float, float, float, float]] = field(default_factory=list)

    def instance(self, category: str, room: int, room_name: str, object_id: int | None = None) -> int:
        iid = len(self.instances) + 1
        self.instances.append(Instance(iid, category, room, room_name, object_id))
        return iid

    def material(self, texture: str, rgb: RGB, alpha: float = 1.0, emission: float = 0.0) -> str:
        key = (texture, (round(rgb[0], 3), round(rgb[1], 3), round(rgb[2], 3)), alpha, emission)
        if key not in self.materials:
            self.materials[key] = f"m{len(self.materials)}"
        return self.materials[key]

    def geom(
        self,
        iid: int,
        kind: str,
        pos: tuple[float, float, float],
        size: tuple[float, ...],
        quat: tuple[float, ...],
        material: str,
    ) -> None:
        size = tuple(max(v, 1e-4) for v in size)
        if kind == "cylinder":
            radius = math.hypot(size[0], size[1])
        elif kind == "sphere":
            radius = size[0]
        else:
            radius = math.sqrt(sum(v * v for v in size))
        self.spheres.append((pos[0], pos[1], pos[2], radius))
        self.geoms.append(
            f'<geom type="{kind}" pos="{_fmt(pos)}" size="{_fmt(size)}" quat="{_fmt(quat)}" '
            f'material="{material}"/>'
        )
        self.geom_instance.append(iid)

    def box_world(
        self,
        iid: int,
        lo: tuple[float, float, float],
        hi: tuple[float, float, float],
        material: str,
        orient: str,
    ) -> None:
        """An axis-aligned world box, oriented so its textured faces are the ones people look at."""
        cx, cy, cz = ((lo[i] + hi[i]) / 2.0 for i in range(3))
        hx, hy, hz = (max((hi[i] - lo[i]) / 2.0, 1e-4) for i in range(3))
        if orient == "flat":
            self.geom(iid, "box", (cx, cy, cz), (hx, hz, hy), _Q_FLAT, material)
        elif orient == "along_z":
            self.geom(iid, "box", (cx, cy, cz), (hz, hy, hx), _Q_ALONG_Z, material)
        else:
            self.geom(iid, "box", (cx, cy, cz), (hx, hy, hz), (1.0, 0.0, 0.0, 0.0), material)

    def assets_xml(self) -> tuple[str, dict[str, bytes]]:
        lines, files = [], {}
        for tex in sorted({k[0] for k in self.materials}):
            files[f"{tex}.png"] = texture_png(tex)
            lines.append(f'<texture name="t_{tex}" type="2d" file="{tex}.png"/>')
        for (tex, rgb, alpha, emission), name in self.materials.items():
            rep = 1.0 / TILE_M[tex]
            spec = {"metal": 0.5, "glass": 0.6, "ceramic": 0.4, "plastic": 0.3, "marble": 0.3}.get(tex, 0.05)
            lines.append(
                f'<material name="{name}" texture="t_{tex}" texrepeat="{rep:.4g} {rep:.4g}" '
                f'texuniform="true" rgba="{_fmt(rgb)} {alpha:.3g}" emission="{emission:.3g}" '
                f'specular="{spec}" shininess="0.4"/>'
            )
        return "\n".join(lines), files


def _wall_orient(piece: WallPiece) -> str:
    dx = piece.max[0] - piece.min[0]
    dz = piece.max[2] - piece.min[2]
    return "along_z" if dx < dz else "x"


def _add_object_parts(
    w: _SceneWriter, iid: int, pos: tuple[float, float, float], yaw: float, parts: list[Part]
) -> None:
    qy = _q_yaw(yaw)
    c, s = math.cos(yaw), math.sin(yaw)
    for p in parts:
        lx, ly, lz = p.centre
        world = (pos[0] + c * lx + s * lz, pos[1] + ly, pos[2] - s * lx + c * lz)
        mat = w.material(p.material, p.rgb, p.alpha, p.emission)
        if p.shape == "box":
            w.geom(iid, "box", world, p.half, qy, mat)
        elif p.shape == "ellipsoid":
            w.geom(iid, "ellipsoid", world, p.half, qy, mat)
        elif p.axis_z:
            w.geom(iid, "cylinder", world, (p.half[0], p.half[1]), qy, mat)
        else:
            w.geom(iid, "cylinder", world, (p.half[0], p.half[1]), _q_mul(qy, _Q_FLAT), mat)


def _wall_box(
    w: _SceneWriter,
    iid: int,
    axis: str,
    at: tuple[float, float],
    a0: float,
    a1: float,
    y0: float,
    y1: float,
    d0: float,
    d1: float,
    material: str,
) -> None:
    """A box in the plane of a wall through ``at``: ``a`` along the wall, ``d`` across it (offsets)."""
    if axis == "x":
        w.box_world(iid, (a0, y0, at[1] + d0), (a1, y1, at[1] + d1), material, "x")
    else:
        w.box_world(iid, (at[0] + d0, y0, a0), (at[0] + d1, y1, a1), material, "along_z")


def _add_windows(w: _SceneWriter, house: HouseSpec) -> None:
    sky = (0.75, 0.87, 1.0)
    pane = w.material("glass", sky, 1.0, 0.65)
    frame = w.material("plastic", COLOURS["white"])
    for win in house.windows:
        room = house.rooms[win.room]
        iid = w.instance("window", room.index, room.name)
        a = win.position[0] if win.axis == "x" else win.position[1]
        half, t, deep = win.width / 2.0, 0.05, HALF_T + 0.01
        mid = (win.sill + win.top) / 2.0
        # (a0, a1, y0, y1, half depth, material): pane, sill, head, jambs, mullion, transom
        boxes = [
            (a - half, a + half, win.sill, win.top, 0.01, pane),
            (a - half, a + half, win.sill, win.sill + t, deep + 0.01, frame),
            (a - half, a + half, win.top - t, win.top, deep, frame),
            (a - half, a - half + t, win.sill, win.top, deep, frame),
            (a + half - t, a + half, win.sill, win.top, deep, frame),
            (a - 0.02, a + 0.02, win.sill, win.top, 0.02, frame),
            (a - half, a + half, mid - 0.02, mid + 0.02, 0.02, frame),
        ]
        for a0, a1, y0, y1, d, m in boxes:
            _wall_box(w, iid, win.axis, win.position, a0, a1, y0, y1, -d, d, m)


def _add_door_casings(w: _SceneWriter, house: HouseSpec) -> None:
    for door in house.doors:
        x, z = door.position
        a = x if door.axis == "x" else z
        half, trim, top = door.width / 2.0, 0.07, DOOR_HEIGHT_M
        for ridx in door.rooms:
            room = house.rooms[ridx]
            # the casing of an open interior door: what a detector (and R2R's annotators) call a door
            iid = w.instance("door", room.index, room.name)
            mat = w.material("wood", COLOURS["white"] if ridx % 2 else COLOURS["beige"])
            # the side of the wall the room lies on
            side = 1.0 if (room.z0 >= z - 1e-6 if door.axis == "x" else room.x0 >= x - 1e-6) else -1.0
            f0, f1 = sorted((side * HALF_T, side * (HALF_T + 0.015)))
            for a0, a1, y0, y1 in (
                (a - half - trim, a - half, 0.0, top + trim),
                (a + half, a + half + trim, 0.0, top + trim),
                (a - half, a + half, top, top + trim),
            ):
                _wall_box(w, iid, door.axis, door.position, a0, a1, y0, y1, f0, f1, mat)


def _add_front_door(w: _SceneWriter, house: HouseSpec) -> None:
    fd = house.front_door
    if fd is None:
        return
    room = house.rooms[fd.room]
    iid = w.instance("door", room.index, room.name)
    x, z = fd.position
    half = fd.width / 2.0
    side = 1.0 if room.z0 >= z - 1e-6 else -1.0
    z0, z1 = sorted((z + side * HALF_T, z + side * (HALF_T + 0.04)))
    leaf = w.material("wood", COLOURS["dark brown"])
    w.box_world(iid, (x - half, 0.0, z0), (x + half, DOOR_HEIGHT_M, z1), leaf, "x")
    trim = w.material("wood", COLOURS["white"])
    w.box_world(iid, (x - half - 0.07, 0.0, z0), (x - half, DOOR_HEIGHT_M + 0.07, z1 + 0.01), trim, "x")
    w.box_world(iid, (x + half, 0.0, z0), (x + half + 0.07, DOOR_HEIGHT_M + 0.07, z1 + 0.01), trim, "x")
    w.box_world(iid, (x - half, DOOR_HEIGHT_M, z0), (x + half, DOOR_HEIGHT_M + 0.07, z1 + 0.01), trim, "x")
    knob = w.material("metal", COLOURS["silver"])
    zk = z1 + 0.03 if side > 0 else z0 - 0.03
    w.geom(iid, "sphere", (x + half - 0.1, 1.0, zk), (0.03,), (1.0, 0.0, 0.0, 0.0), knob)


def build_scene(
    house: HouseSpec, camera_height_m: float, fovy_deg: float, width: int, height: int
) -> SceneBuild:
    """MJCF of ``house`` with a mocap ``agent`` body holding the camera ``eye``."""
    w = _SceneWriter()
    hgt = house.wall_height
    for room in house.rooms:
        floor_iid = w.instance("floor", room.index, room.name)
        mat = w.material(room.floor_material, COLOURS[room.floor_colour])
        w.box_world(floor_iid, (room.x0, -0.02, room.z0), (room.x1, 0.0, room.z1), mat, "flat")
        ceil_iid = w.instance("ceiling", room.index, room.name)
        w.box_world(
            ceil_iid,
            (room.x0, hgt, room.z0),
            (room.x1, hgt + 0.02, room.z1),
            w.material("plaster", COLOURS["white"], 1.0, 0.35),
            "flat",
        )
        cx, cz = room.center_xz
        light_iid = w.instance("ceiling light", room.index, room.name)
        w.geom(
            light_iid,
            "cylinder",
            (cx, hgt - 0.01, cz),
            (0.18, 0.01),
            _Q_FLAT,
            w.material("plastic", (1.0, 0.98, 0.9), 1.0, 0.8),
        )
    wall_ids = {room.index: w.instance("wall", room.index, room.name) for room in house.rooms}
    for piece in house.walls:
        room = house.rooms[piece.room]
        mat = w.material(room.wall_material, COLOURS[room.wall_colour])
        w.box_world(wall_ids[piece.room], piece.min, piece.max, mat, _wall_orient(piece))
    _add_windows(w, house)
    _add_door_casings(w, house)
    _add_front_door(w, house)
    for obj in house.objects:
        room = house.rooms[obj.room]
        iid = w.instance(obj.category, room.index, room.name, obj.id)
        _add_object_parts(w, iid, obj.position, obj.yaw_rad, object_parts(obj))

    assets_xml, files = w.assets_xml()
    x0, z0, x1, z1 = house.bounds_xz
    xml = f"""<mujoco model={quoteattr(house.scene_id)}>
<compiler angle="radian"/>
<option gravity="0 -9.81 0"/>
<statistic extent="{_EXTENT}" center="{_fmt(((x0 + x1) / 2, 1.2, (z0 + z1) / 2))}"/>
<visual>
  <global offwidth="{width}" offheight="{height}" fovy="{fovy_deg:.6g}"/>
  <quality shadowsize="0" offsamples="0" numslices="12" numstacks="6" numquads="1"/>
  <headlight active="1" ambient="0.42 0.42 0.42" diffuse="0 0 0" specular="0 0 0"/>
  <map znear="{Z_NEAR_M / _EXTENT:.6g}" zfar="{Z_FAR_M / _EXTENT:.6g}"/>
</visual>
<asset>
{assets_xml}
</asset>
<worldbody>
<light directional="true" castshadow="false" dir="0.35 -1 0.55" diffuse=".42 .42 .4" specular=".08 .08 .08"/>
<light directional="true" castshadow="false" dir="-0.6 -0.5 -0.35" diffuse="0.22 0.22 0.24" specular="0 0 0"/>
{chr(10).join(w.geoms)}
<body name="agent" mocap="true" pos="0 0 0">
  <camera name="eye" pos="0 {camera_height_m:.6g} 0" fovy="{fovy_deg:.6g}"/>
</body>
</worldbody>
</mujoco>"""
    return SceneBuild(xml, files, w.geom_instance, w.instances, w.spheres)


# ---- rendering ----------------------------------------------------------------------------------


def fovy_from_hfov(hfov_deg: float, width: int, height: int) -> float:
    """Vertical field of view (MuJoCo's ``fovy``) for a horizontal one on a ``width`` x ``height`` image."""
    return math.degrees(2.0 * math.atan(math.tan(math.radians(hfov_deg) / 2.0) * height / width))


@dataclass
class Frame:
    rgb: NDArray[np.uint8]
    depth: NDArray[np.float32] | None = None
    semantic: NDArray[np.int32] | None = None


class _Culler:
    """Conservative view culling: geoms outside the view frustum, or in rooms that no chain of doorways
    inside the frustum connects to the camera's room, are hidden (``geom_rgba`` alpha 0 makes
    ``mjv_updateScene`` skip a geom). Walls are opaque and windows are opaque panes, so a room is only
    ever seen through doorways; the rendered image is the same as without culling."""

    def __init__(self, house: HouseSpec, scene: SceneBuild, hfov_deg: float, fovy_deg: float) -> None:
        sph = np.asarray(scene.geom_spheres, dtype=np.float64)
        self.centres = sph[:, :3]
        self.radii = sph[:, 3]
        room_of_instance = np.array([-1] + [i.room for i in scene.instances], dtype=np.int64)
        self.geom_room = room_of_instance[np.asarray(scene.geom_instance, dtype=np.int64)]
        self.rooms = [(r.x0, r.z0, r.x1, r.z1) for r in house.rooms]
        self.doors = []
        for d in house.doors:
            centre = (d.position[0], DOOR_HEIGHT_M / 2.0, d.position[1])
            self.doors.append((centre, math.hypot(d.width / 2.0, DOOR_HEIGHT_M / 2.0) + HALF_T, d.rooms))
        a, b = math.radians(hfov_deg) / 2.0, math.radians(fovy_deg) / 2.0
        self.cos_a, self.sin_a, self.cos_b, self.sin_b = math.cos(a), math.sin(a), math.cos(b), math.sin(b)

    def _inside(self, v: NDArray[np.float64], radius: NDArray[np.float64], yaw: float) -> NDArray[np.bool_]:
        c, s = math.cos(yaw), math.sin(yaw)
        depth = -s * v[:, 0] - c * v[:, 2]  # along forward (-sin, 0, -cos)
        right = c * v[:, 0] - s * v[:, 2]
        up = v[:, 1]
        ok = depth > Z_NEAR_M - radius
        ok &= np.abs(right) * self.cos_a - depth * self.sin_a < radius
        ok &= np.abs(up) * self.cos_b - depth * self.sin_b < radius
        return ok

    def visible(self, camera_xyz: NDArray[np.float64], yaw: float) -> NDArray[np.bool_]:
        x, z = float(camera_xyz[0]), float(camera_xyz[2])
        pad = 0.2
        seen = {
            i
            for i, (x0, z0, x1, z1) in enumerate(self.rooms)
            if x0 - pad <= x <= x1 + pad and z0 - pad <= z <= z1 + pad
        }
        if self.doors:
            centres = np.array([d[0] for d in self.doors]) - camera_xyz
            door_in_view = self._inside(centres, np.array([d[1] for d in self.doors]), yaw)
            grew = True
            while grew:
                grew = False
                for (_, _, (ra, rb)), ok in zip(self.doors, door_in_view, strict=True):
                    if ok and (ra in seen) != (rb in seen):
                        seen.add(rb if ra in seen else ra)
                        grew = True
        room_ok = np.zeros(len(self.rooms) + 1, dtype=bool)
        room_ok[list(seen)] = True
        return room_ok[self.geom_room] & self._inside(self.centres - camera_xyz, self.radii, yaw)


_LIVE: weakref.WeakSet[HouseRenderer] = weakref.WeakSet()


class _GLThread:
    """The thread that owns the process's OpenGL contexts: every GL call of the renderers runs on it.

    An EGL (or OSMesa) context is current in one thread at a time, and MuJoCo's depth set-up holds
    only for the first context of a process (see ``_SHARED_GL``), so renderers cannot make their own
    context current wherever they are called from. LangGraph runs nodes on worker threads
    (``stream(..., subgraphs=True)``, ``astream``, its thread pool): rendering from any of them hands
    the work to this thread and waits (a few microseconds against milliseconds of rendering)."""

    def __init__(self) -> None:
        self.pid = os.getpid()
        self.jobs: queue.SimpleQueue[tuple[Callable[[], Any], list[Any], threading.Event] | None] = (
            queue.SimpleQueue()
        )
        self.thread = threading.Thread(target=self._loop, name="lgvln-gl", daemon=True)
        self.thread.start()

    def _loop(self) -> None:
        while True:
            job = self.jobs.get()
            if job is None:
                return
            fn, box, done = job
            try:
                box.append((True, fn()))
            except BaseException as exc:
                box.append((False, exc))
            done.set()

    def run(self, fn: Callable[[], Any]) -> Any:
        if threading.current_thread() is self.thread:
            return fn()
        box: list[Any] = []
        done = threading.Event()
        self.jobs.put((fn, box, done))
        done.wait()
        ok, value = box[0]
        if not ok:
            raise value
        return value


_GL_THREAD: _GLThread | None = None
_GL_LOCK = threading.Lock()


def on_gl_thread(fn: Callable[[], Any]) -> Any:
    """Runs ``fn()`` on the process's GL thread (started on first use, again after a fork)."""
    global _GL_THREAD
    with _GL_LOCK:
        if _GL_THREAD is None or _GL_THREAD.pid != os.getpid() or not _GL_THREAD.thread.is_alive():
            _GL_THREAD = _GLThread()
            _SHARED_GL.clear()  # contexts of a parent process are not ours
        worker = _GL_THREAD
    return worker.run(fn)


#: one OpenGL context per image size, shared by every renderer of the process. MuJoCo sets up its
#: reverse-z depth (clip control) only in the first context a process creates: a renderer made on a
#: second context while the first is alive reads a depth buffer at the far plane everywhere (RGB is
#: fine), so an agent evaluated after another episode in the same process would be blind to
#: obstacles. Each renderer has its own MjrContext (and offscreen framebuffer) on the shared context.
_SHARED_GL: dict[tuple[int, int], Any] = {}


def _shared_gl_context(width: int, height: int) -> Any:
    key = (int(width), int(height))
    if key not in _SHARED_GL:
        _SHARED_GL[key] = _gl_context(width, height)
    return _SHARED_GL[key]


@atexit.register
def _close_all() -> None:
    # free GL contexts before interpreter shutdown tears down the modules their destructors need
    def free_all() -> None:
        for r in list(_LIVE):
            # at exit the EGL display may already be gone: then there is nothing left to free
            with contextlib.suppress(Exception):
                r.close()
        for gl in list(_SHARED_GL.values()):
            with contextlib.suppress(Exception):
                gl.free()
        _SHARED_GL.clear()

    if _GL_THREAD is not None and _GL_THREAD.pid == os.getpid() and _GL_THREAD.thread.is_alive():
        with contextlib.suppress(Exception):
            _GL_THREAD.run(free_all)
    _SHARED_GL.clear()


class HouseRenderer:
    """Offscreen renderer of one house (its own MjrContext on the process's shared OpenGL context;
    not thread-safe)."""

    def __init__(
        self,
        house: HouseSpec,
        width: int = 224,
        height: int = 224,
        hfov_deg: float = 90.0,
        camera_height_m: float = 1.25,
        cull: bool = True,
    ) -> None:
        if width <= 0 or height <= 0 or not 0.0 < hfov_deg < 180.0 or camera_height_m <= 0.0:
            raise ValueError(
                f"bad camera: {width}x{height} px, hfov {hfov_deg} deg, height {camera_height_m} m"
            )
        gl_backend()
        import mujoco

        self._mj = mujoco
        self.house = house
        self.width, self.height = width, height
        self.hfov_deg = hfov_deg
        self.fovy_deg = fovy_from_hfov(hfov_deg, width, height)
        self.camera_height_m = camera_height_m
        scene = build_scene(house, camera_height_m, self.fovy_deg, width, height)
        self.instances: list[Instance] = scene.instances
        self.model = mujoco.MjModel.from_xml_string(scene.xml, assets=scene.assets)
        if self.model.ngeom != len(scene.geom_instance):
            raise AssertionError("geom count differs from the scene description")
        self._geom_instance = np.asarray(scene.geom_instance, dtype=np.int32)
        self._culler = _Culler(house, scene, hfov_deg, self.fovy_deg) if cull else None
        self.data = mujoco.MjData(self.model)

        def make_context() -> None:
            self._gl = _shared_gl_context(width, height)
            self._gl.make_current()
            self._ctx = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_100)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
            self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR

        on_gl_thread(make_context)
        self._scene = mujoco.MjvScene(self.model, maxgeom=self.model.ngeom + 16)
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._cam.fixedcamid = 0
        self._opt = mujoco.MjvOption()
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._rgb = np.empty((height, width, 3), dtype=np.uint8)
        self._depth = np.empty((height, width), dtype=np.float32)
        # reverse-z depth buffer -> metric z-depth (as mujoco.Renderer, in float64)
        near = float(np.float32(self.model.vis.map.znear * self.model.stat.extent))
        far = float(np.float32(self.model.vis.map.zfar * self.model.stat.extent))
        c_coef = -(far + near) / (far - near)
        d_coef = -(2.0 * far * near) / (far - near)
        self._c = -0.5 * c_coef - 0.5
        self._d = -0.5 * d_coef
        self._closed = False
        _LIVE.add(self)

    @property
    def ngeom(self) -> int:
        """Geoms in the house model."""
        return int(self.model.ngeom)

    @property
    def geoms_drawn(self) -> int:
        """Geoms that survived view culling in the last frame."""
        return int(self._scene.ngeom)

    def _update(self, position_xyz: tuple[float, float, float] | NDArray[np.float64], yaw_rad: float) -> None:
        mj = self._mj
        if self._closed:
            raise RuntimeError("renderer is closed")
        self.data.mocap_pos[0] = (float(position_xyz[0]), float(position_xyz[1]), float(position_xyz[2]))
        self.data.mocap_quat[0] = _q_yaw(float(yaw_rad))
        if self._culler is not None:
            eye = np.array(
                [
                    float(position_xyz[0]),
                    float(position_xyz[1]) + self.camera_height_m,
                    float(position_xyz[2]),
                ]
            )
            self.model.geom_rgba[:, 3] = self._culler.visible(eye, float(yaw_rad))
        mj.mj_kinematics(self.model, self.data)
        mj.mj_camlight(self.model, self.data)
        self._gl.make_current()
        # the context is shared: bind this renderer's own offscreen framebuffer
        mj.mjr_setBuffer(mj.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        mj.mjv_updateScene(
            self.model, self.data, self._opt, None, self._cam, mj.mjtCatBit.mjCAT_ALL, self._scene
        )

    def render(
        self,
        position_xyz: tuple[float, float, float] | NDArray[np.float64],
        yaw_rad: float,
        depth: bool = True,
        semantic: bool = False,
    ) -> Frame:
        """A frame from the agent at ``position_xyz`` (its feet) turned ``yaw_rad`` about +y.

        RGB and depth come from one render pass; the segmentation is a second pass, only when asked.
        Safe to call from any thread (the GL work runs on the process's GL thread).
        """
        out: Frame = on_gl_thread(lambda: self._render(position_xyz, yaw_rad, depth, semantic))
        return out

    def _render(
        self,
        position_xyz: tuple[float, float, float] | NDArray[np.float64],
        yaw_rad: float,
        depth: bool,
        semantic: bool,
    ) -> Frame:
        mj = self._mj
        self._update(position_xyz, yaw_rad)
        mj.mjr_render(self._rect, self._scene, self._ctx)
        mj.mjr_readPixels(self._rgb, self._depth if depth else None, self._rect, self._ctx)
        frame = Frame(rgb=np.ascontiguousarray(self._rgb[::-1]))
        if depth:
            raw = self._depth[::-1].astype(np.float64)
            frame.depth = (self._d / (raw + self._c)).astype(np.float32)
        if semantic:
            frame.semantic = self._render_semantic()
        return frame

    def _render_semantic(self) -> NDArray[np.int32]:
        mj = self._mj
        flags = self._scene.flags
        flags[mj.mjtRndFlag.mjRND_SEGMENT] = 1
        flags[mj.mjtRndFlag.mjRND_IDCOLOR] = 1
        try:
            mj.mjr_render(self._rect, self._scene, self._ctx)
            seg = np.empty((self.height, self.width, 3), dtype=np.uint8)
            mj.mjr_readPixels(seg, None, self._rect, self._ctx)
        finally:
            flags[mj.mjtRndFlag.mjRND_SEGMENT] = 0
            flags[mj.mjtRndFlag.mjRND_IDCOLOR] = 0
        seg = seg[::-1].astype(np.int32)
        segid = seg[..., 0] + (seg[..., 1] << 8) + (seg[..., 2] << 16)
        lut = self._segid_lut()
        out: NDArray[np.int32] = lut[np.clip(segid, 0, len(lut) - 1)]
        return out

    def _segid_lut(self) -> NDArray[np.int32]:
        mj = self._mj
        n = self._scene.ngeom
        lut = np.zeros(n + 2, dtype=np.int32)
        for i in range(n):
            g = self._scene.geoms[i]
            if g.segid >= 0 and g.objtype == mj.mjtObj.mjOBJ_GEOM and 0 <= g.objid < len(self._geom_instance):
                lut[g.segid + 1] = self._geom_instance[g.objid]
        return lut

    def instance_category(self, semantic: NDArray[np.int32]) -> NDArray[np.object_]:
        """Category name of every pixel of a segmentation (``""`` where nothing was hit)."""
        names = np.array([""] + [i.category for i in self.instances], dtype=object)
        return names[semantic]

    def instance_room(self, semantic: NDArray[np.int32]) -> NDArray[np.int16]:
        """Room index of every pixel of a segmentation (-1 where nothing was hit)."""
        rooms = np.array([-1] + [i.room for i in self.instances], dtype=np.int16)
        out: NDArray[np.int16] = rooms[semantic]
        return out

    def close(self) -> None:
        if not self._closed:
            self._closed = True

            def free() -> None:
                self._gl.make_current()
                self._ctx.free()

            on_gl_thread(free)

    def __enter__(self) -> HouseRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
