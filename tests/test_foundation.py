"""The house stands: packages import, the extension's error tree and Sim(3) path work, the CLI answers."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import rust_tools
from evals.cli import build_parser, main


def _random_sim3(rng: np.random.Generator) -> rust_tools.Sim3:
    q = rng.normal(size=4)
    return rust_tools.Sim3(
        float(rng.uniform(0.3, 3.0)), list(q / np.linalg.norm(q)), list(rng.normal(size=3))
    )


def test_packages_import_in_one_process() -> None:
    out = subprocess.run(
        [sys.executable, "-c", "import rust_tools, graph, evals; print(rust_tools.__version__)"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip() == rust_tools.__version__


def test_graph_does_not_import_evals() -> None:
    code = "import sys, graph, graph.config; assert not any(m.startswith('evals') for m in sys.modules)"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_exception_tree() -> None:
    for cls in (rust_tools.ShapeError, rust_tools.InvalidValueError, rust_tools.DegenerateInputError):
        assert issubclass(cls, rust_tools.RustToolsError)
        assert issubclass(cls, ValueError)
    assert issubclass(rust_tools.SnapshotError, rust_tools.RustToolsError)
    assert not issubclass(rust_tools.SnapshotError, ValueError)
    assert rust_tools.RustToolsError.__module__ == "rust_tools._core"


def test_sim3_matrix_compose_inverse() -> None:
    rng = np.random.default_rng(3)
    a, b = _random_sim3(rng), _random_sim3(rng)
    pts = rng.normal(size=(20, 3))
    np.testing.assert_allclose((a @ b).apply(pts), a.apply(b.apply(pts)), atol=1e-12)
    np.testing.assert_allclose((a @ a.inverse()).matrix(), np.eye(4), atol=1e-12)
    m = a.matrix()
    np.testing.assert_allclose(m[:3, :3], a.scale * a.rotation, atol=1e-12)
    np.testing.assert_allclose(rust_tools.Sim3.from_matrix(m).matrix(), m, atol=1e-12)
    s, q, t = a.to_params()
    np.testing.assert_allclose(rust_tools.Sim3(s, q, t).matrix(), m, atol=1e-12)
    assert q[3] >= 0.0


def test_umeyama_recovers_transform_through_python() -> None:
    rng = np.random.default_rng(7)
    truth = _random_sim3(rng)
    src = rng.uniform(-4, 4, size=(100, 3))
    fit = rust_tools.umeyama_sim3(src, truth.apply(src))
    np.testing.assert_allclose(fit.matrix(), truth.matrix(), atol=1e-9)


def test_umeyama_weights_silence_an_outlier() -> None:
    rng = np.random.default_rng(8)
    truth = _random_sim3(rng)
    src = rng.uniform(-4, 4, size=(30, 3))
    dst = truth.apply(src)
    dst[0] += 100.0
    w = np.ones(30)
    w[0] = 0.0
    np.testing.assert_allclose(rust_tools.umeyama_sim3(src, dst, w).matrix(), truth.matrix(), atol=1e-9)
    assert not np.allclose(rust_tools.umeyama_sim3(src, dst).matrix(), truth.matrix(), atol=1e-3)


@pytest.mark.parametrize(
    ("src", "dst", "weights", "error"),
    [
        (np.zeros((5, 2)), np.zeros((5, 2)), None, rust_tools.ShapeError),
        (np.ones((5, 3)), np.ones((4, 3)), None, rust_tools.ShapeError),
        (np.full((5, 3), np.nan), np.ones((5, 3)), None, rust_tools.InvalidValueError),
        (np.eye(3), np.eye(3), np.array([1.0, -1.0, 1.0]), rust_tools.InvalidValueError),
        (np.zeros((0, 3)), np.zeros((0, 3)), None, rust_tools.DegenerateInputError),
        (
            np.outer(np.arange(6.0), [1, 2, 3]),
            np.outer(np.arange(6.0), [1, 2, 3]),
            None,
            rust_tools.DegenerateInputError,
        ),
    ],
)
def test_umeyama_bad_input_raises_clear_errors(
    src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None, error: type[Exception]
) -> None:
    with pytest.raises(error):
        rust_tools.umeyama_sim3(src, dst, weights)


def test_sim3_rejects_bad_parameters() -> None:
    with pytest.raises(rust_tools.InvalidValueError):
        rust_tools.Sim3(0.0)
    with pytest.raises(rust_tools.InvalidValueError):
        rust_tools.Sim3(1.0, [0.0, 0.0, 0.0, 0.0])
    with pytest.raises(rust_tools.ShapeError):
        rust_tools.Sim3.from_matrix(np.eye(3))
    bad = np.eye(4)
    bad[0, 1] = 0.5
    with pytest.raises(rust_tools.InvalidValueError):
        rust_tools.Sim3.from_matrix(bad)


def test_every_subcommand_has_help(capsys: pytest.CaptureFixture[str]) -> None:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, type(parser._subparsers._group_actions[0])))  # type: ignore[union-attr]
    names = list(sub.choices)  # type: ignore[attr-defined]
    assert {"version", "doctor", "demo"} <= set(names)
    for name in names:
        with pytest.raises(SystemExit) as exc:
            main([name, "--help"])
        assert exc.value.code == 0
        assert "usage: lgvln" in capsys.readouterr().out


def test_version_and_doctor_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["version", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["rust_tools"] == rust_tools.__version__
    assert main(["doctor", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    for key in ("python", "rust_tools", "langgraph", "mujoco", "torch", "extras", "render_backends"):
        assert key in report
    assert report["langgraph"] is not None and report["langgraph"].startswith("1.")
    assert any(report["render_backends"].values()), "no MuJoCo render backend works"


def test_console_script_is_installed() -> None:
    exe = subprocess.run(
        [sys.executable, "-m", "evals.cli", "--help"], capture_output=True, text=True, check=True
    )
    assert "doctor" in exe.stdout
