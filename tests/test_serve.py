"""The agent served by LangGraph: ``langgraph dev`` (in-memory runtime) on 127.0.0.1, started and
stopped here, driven with the LangGraph SDK: create a thread, run an episode, stream its updates,
read its history, fork from a checkpoint."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, cast

import pytest

pytest.importorskip("langgraph_api", reason="the serve extra (langgraph-cli[inmem]) is not installed")
from langgraph_sdk import get_sync_client

ROOT = Path(__file__).parent.parent
REQUEST: dict[str, Any] = {"split": "val_seen", "episode": 1, "profile": "oracle", "max_actions": 6}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _config_outside_clone(workdir: Path) -> Path:
    """The repo's ``langgraph.json`` with its paths made absolute, placed in ``workdir``: the in-memory
    runtime keeps its state files in the working directory, which must not be the clone."""
    cfg = json.loads((ROOT / "langgraph.json").read_text())
    cfg["dependencies"] = [str((ROOT / d).resolve()) for d in cfg["dependencies"]]
    graphs: dict[str, str] = cfg["graphs"]
    cfg["graphs"] = {k: str((ROOT / v).resolve()) if v.startswith(".") else v for k, v in graphs.items()}
    out = workdir / "langgraph.json"
    out.write_text(json.dumps(cfg))
    return out


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    port = _free_port()
    log = tmp_path_factory.mktemp("serve") / "langgraph-dev.log"
    exe = Path(sys.executable).with_name("langgraph")
    env = {**os.environ, "LANGGRAPH_CLI_NO_ANALYTICS": "1", "LANGSMITH_TRACING": "false"}
    with log.open("w") as fh:
        proc = subprocess.Popen(
            [
                *(str(exe), "dev", "--config", str(_config_outside_clone(log.parent))),
                *("--host", "127.0.0.1", "--port", str(port), "--no-browser", "--no-reload"),
            ],
            cwd=log.parent,
            stdout=fh,
            stderr=subprocess.STDOUT,
            env=env,
            start_new_session=True,
        )
    url = f"http://127.0.0.1:{port}"
    try:
        client = get_sync_client(url=url)
        deadline = time.monotonic() + 300
        while True:
            assert proc.poll() is None, log.read_text()[-3000:]
            try:
                if client.assistants.search(graph_id="lgvln"):
                    break
            except Exception:
                pass
            assert time.monotonic() < deadline, "langgraph dev did not come up: " + log.read_text()[-3000:]
            time.sleep(1.0)
        yield url
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)


@pytest.mark.slow
def test_sdk_runs_streams_reads_history_and_forks(server: str) -> None:
    client = get_sync_client(url=server)
    thread = client.threads.create()
    tid = thread["thread_id"]
    updates = list(client.runs.stream(tid, "lgvln", input=REQUEST, stream_mode="updates"))
    nodes = [next(iter(u.data)) for u in updates if u.event == "updates" and isinstance(u.data, dict)]
    assert (
        nodes[0] == "episode"
        and "instruction" in nodes
        and "navigation" in nodes
        and nodes[-1] == "termination"
    )
    final = cast(dict[str, Any], client.threads.get_state(tid)["values"])
    assert final["done"] is True and 0 < len(final["action_history"]) <= REQUEST["max_actions"]
    assert final["record"]["metrics"]["steps_taken"] == len(final["action_history"])
    history = [cast(dict[str, Any], h) for h in client.threads.get_history(tid, limit=100)]
    nav = [h for h in history if h["values"].get("phase") == "navigation" and h["values"].get("step") == 2]
    assert nav, [h["values"].get("step") for h in history]
    # fork: the same thread from step 2, told that the monitor saw a failure
    cid = nav[-1]["checkpoint_id"]
    forked = client.threads.update_state(tid, {"signal": "failure"}, as_node="navigation", checkpoint_id=cid)
    out = client.runs.wait(tid, "lgvln", input=None, checkpoint_id=forked["checkpoint"]["checkpoint_id"])
    assert isinstance(out, dict) and out["done"] is True
    assert out["action_history"][:2] == final["action_history"][:2], "the fork shares the steps before it"
    assert out["recoveries"] >= 1, "the forked episode went through recovery"
