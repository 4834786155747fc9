"""``lgvln version``, ``lgvln doctor`` and ``lgvln demo``."""

from __future__ import annotations

import argparse
import importlib.metadata
import importlib.util
import json
import os
import platform
import subprocess
import sys
from typing import Any

import rust_tools

#: optional extras of pyproject.toml and the module that shows each is installed
EXTRAS: dict[str, list[str]] = {
    "models": ["transformers", "diffusers", "torchvision"],
    "llm": ["langchain_openai", "langchain_anthropic", "langchain_ollama"],
    "habitat": ["habitat_sim"],
    "distributed": ["ray"],
    "postgres": ["langgraph.checkpoint.postgres", "psycopg"],
}

_RENDER_PROBE = """
import mujoco
m = mujoco.MjModel.from_xml_string(
    '<mujoco><worldbody><light pos="0 0 3"/><geom type="box" size="1 1 .1"/></worldbody></mujoco>')
r = mujoco.Renderer(m, 32, 32)
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
r.update_scene(d)
assert r.render().shape == (32, 32, 3)
"""


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def _module_present(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except (ModuleNotFoundError, ValueError):
        return False


def _extra_present(name: str, modules: list[str]) -> bool:
    # one provider is enough for `llm`; the other extras need all of their modules
    found = [_module_present(m) for m in modules]
    return any(found) if name == "llm" else all(found)


def _render_backend_works(backend: str) -> bool:
    env = dict(os.environ, MUJOCO_GL=backend)
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _RENDER_PROBE], env=env, capture_output=True, timeout=60, check=False
        )
    except subprocess.TimeoutExpired:
        return False
    return proc.returncode == 0


def doctor_report() -> dict[str, Any]:
    """Versions of the main parts and which optional extras and render backends work."""
    return {
        "python": platform.python_version(),
        "rust_tools": rust_tools.__version__,
        "lg_vln": _version("lg-vln"),
        "langgraph": _version("langgraph"),
        "mujoco": _version("mujoco"),
        "torch": _version("torch"),
        "gymnasium": _version("gymnasium"),
        "open3d": _version("open3d"),
        "numpy": _version("numpy"),
        "extras": {name: _extra_present(name, mods) for name, mods in EXTRAS.items()},
        "render_backends": {b: _render_backend_works(b) for b in ("egl", "osmesa")},
    }


def _cmd_version(args: argparse.Namespace) -> int:
    info = {"lg_vln": _version("lg-vln"), "rust_tools": rust_tools.__version__}
    if args.json:
        print(json.dumps(info))
    else:
        print(f"lgvln {info['lg_vln']} (rust_tools {info['rust_tools']})")
    return 0


def _cmd_doctor(args: argparse.Namespace) -> int:
    report = doctor_report()
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    for key, value in report.items():
        if isinstance(value, dict):
            shown = ", ".join(f"{k}: {'yes' if v else 'no'}" for k, v in value.items())
            print(f"{key:16s} {shown}")
        else:
            print(f"{key:16s} {value if value is not None else 'not installed'}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from evals.demo import run_demo
    from graph.store import StoreError

    try:
        result = run_demo(args.profile, args.episode, args.db, args.out)
    except StoreError as exc:
        # e.g. a database written by an older version: say so, do not touch it
        print(f"lgvln demo: {exc} (give another --db, or remove that file)", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result))
        return 0
    m = result["metrics"]
    print(f"episode {result['episode_id']} in {result['scene_id']} ({result['profile']} profile)")
    print(f"instruction: {result['instruction']}")
    print(
        f"outcome {result['outcome']}, sub-instructions done {result['sub_instructions_done']}, "
        f"{result['steps']} actions, {result['seconds']:.0f} s"
    )
    if m:
        print(
            f"success {m['success']:.0f}  spl {m['spl']:.3f}  oracle success {m['oracle_success']:.0f}  "
            f"distance to goal {m['distance_to_goal']:.2f} m  ndtw {m['ndtw']:.3f}  "
            f"path {m['path_length']:.2f} m"
        )
    print(f"map: {result['map_png']}")
    print(
        f"checkpoints: {result['db']} (thread {result['thread']}); try `lgvln history {result['thread']} "
        f"--db {result['db']}` and `lgvln trace {result['thread']} --db {result['db']} --summary`"
    )
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser("version", help="print the versions of lgvln and its extension")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_version)

    p = sub.add_parser("doctor", help="check the installation: versions, extras, render backends")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_doctor)

    p = sub.add_parser("demo", help="run one full episode of the agent on the embedded default")
    p.add_argument(
        "--profile", default="mono", choices=("oracle", "hybrid", "mono"), help="perception profile"
    )
    p.add_argument("--episode", type=int, default=1, help="episode id of the generated val_unseen split")
    p.add_argument("--db", default="runs/demo.db", help="checkpoint database (default %(default)s)")
    p.add_argument("--out", default="runs/demo", help="where the map picture goes (default %(default)s)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_cmd_demo)
