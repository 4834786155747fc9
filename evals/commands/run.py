"""``lgvln run``, ``resume``, ``history``, ``fork``, ``trace``, ``map`` and ``graph check|show|nodes``:
one episode of the LangGraph agent with SQLite checkpoints, exact resume, time travel, the trace of
every node and tool call, and the map a thread built."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from graph.topology import NodeLibrary

DEFAULT_DB = "runs/lgvln.db"


def _episode_id(text: str) -> int:
    """``--episode``: an integer episode id of 64 bits (R2R-CE ids are)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"an episode id is an integer, got {text!r}") from None
    if not -(2**63) <= value < 2**63:
        raise argparse.ArgumentTypeError(f"an episode id is a 64-bit integer, got {text}")
    return value


def _fail(msg: str) -> int:
    print(f"lgvln: error: {msg}", file=sys.stderr)
    return 2


def _open_store(db: str, must_exist: bool) -> Any:
    """The store ``--db`` names (an SQLite path, or a postgresql:// URL: see graph.store.open_store)."""
    from graph.store import is_server_url, open_store

    if must_exist and not is_server_url(db) and not Path(db).exists():
        raise FileNotFoundError(f"checkpoint database {db} does not exist")
    return open_store(db)


def _trace_base(db: str) -> str:
    """Traces go beside an SQLite file; for a server store, under runs/ named after the server's
    database (``runs/<host>_<port>_<dbname>``, no credentials)."""
    import urllib.parse

    from graph.store import is_server_url

    if not is_server_url(db):
        return db
    u = urllib.parse.urlsplit(db)
    name = f"{u.hostname or 'local'}_{u.port or 5432}_{u.path.strip('/') or 'postgres'}"
    return str(Path("runs") / "".join(c if c.isalnum() or c in "-_." else "_" for c in name))


def _setup_otel(args: argparse.Namespace) -> None:
    """OpenTelemetry export of every trace span: --otel-endpoint, else the OTEL_EXPORTER_OTLP_*
    environment (read when the runner installs its tracer)."""
    from graph import tracing

    if getattr(args, "otel_endpoint", None):
        tracing.configure_otel(endpoint=args.otel_endpoint)


def _summary(thread: str, out: dict[str, Any]) -> dict[str, Any]:
    rec = out.get("record") or {}
    return {
        "thread": thread,
        "episode_id": out.get("episode_id"),
        "actions": list((out.get("env_state") or {}).get("actions", [])),
        "outcome": rec.get("outcome") or out.get("outcome"),
        "steps": out.get("step"),
        "metrics": rec.get("metrics", {}),
    }


def _print_summary(s: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(s))
        return
    m = s["metrics"]
    print(f"thread {s['thread']}  episode {s['episode_id']}  outcome {s['outcome']}  steps {s['steps']}")
    if m:
        print(
            f"  success {m.get('success')}  spl {m.get('spl', 0):.3f}  "
            f"oracle_success {m.get('oracle_success')}  "
            f"distance_to_goal {m.get('distance_to_goal', 0):.2f} m  ndtw {m.get('ndtw', 0):.3f}  "
            f"path_length {m.get('path_length', 0):.2f} m"
        )


def _guard(fn: Any) -> Any:
    """Turns the expected failures into one clear line and exit code 2."""

    def run(args: argparse.Namespace) -> int:
        from evals.agent import AgentSetupError
        from evals.datasets.r2r_ce import EpisodeFormatError
        from graph.instructions import InstructionError
        from graph.perception.errors import ProfileUnavailableError
        from graph.runner import RunError
        from graph.store import StoreError
        from graph.topology import TopologyError
        from graph.tracing import TraceFileError, TracingConfigError

        try:
            code: int = fn(args)
            return code
        except (
            AgentSetupError,
            EpisodeFormatError,
            InstructionError,
            ProfileUnavailableError,
            RunError,
            StoreError,
            TopologyError,
            TraceFileError,
            TracingConfigError,
            FileNotFoundError,
        ) as exc:
            return _fail(str(exc))

    return run


def cmd_run(args: argparse.Namespace) -> int:
    from evals.agent import RunSpec, build_runner, trace_file

    spec = RunSpec(
        episode_id=args.episode,
        profile=args.profile,
        episodes=args.episodes,
        split=args.split,
        topology=args.topology,
        granularity="node" if args.checkpoint_every == "node" else "step",
        max_actions=args.max_actions,
        parser=args.parser,
        model=args.model,
    )
    _setup_otel(args)
    store = _open_store(args.db, must_exist=False)
    with store:
        runner, ep = build_runner(
            spec, store, trace_path=trace_file(_trace_base(args.db), args.thread), rerun_path=args.rerun
        )
        text = ep.instruction.instruction_text
        try:
            parser = runner.ctx.parser
            if spec.parser == "rules" and parser is not None:
                # an empty or garbage instruction fails here, before any checkpoint
                parser.parse(text)
            out = runner.start(
                args.thread, str(ep.episode_id), text, int(ep.episode_id), {"spec": spec.to_json()}
            )
        finally:
            if runner.ctx.recorder is not None:
                # the recording is written by a background thread: flush it before returning
                runner.ctx.recorder.close()
        _print_summary(_summary(args.thread, dict(out)), args.json)
    return 0


def cmd_resume(args: argparse.Namespace) -> int:
    from evals.agent import build_runner, spec_of_thread, trace_file

    _setup_otel(args)
    with _open_store(args.db, must_exist=True) as store:
        spec = spec_of_thread(store, args.thread)
        runner, _ = build_runner(spec, store, trace_path=trace_file(_trace_base(args.db), args.thread))
        out = runner.resume(args.thread)
        _print_summary(_summary(args.thread, dict(out)), args.json)
    return 0


def cmd_history(args: argparse.Namespace) -> int:
    from evals.agent import inspect_runner
    from graph.runner import load_thread_meta

    with _open_store(args.db, must_exist=True) as store:
        runner = inspect_runner(store, args.thread)
        rows = runner.history(args.thread)
        parent = load_thread_meta(store, args.thread).get("forked_from")
    if args.json:
        print(
            json.dumps(
                {"thread": args.thread, "forked_from": parent, "checkpoints": [r.to_json() for r in rows]}
            )
        )
        return 0
    if parent:
        print(
            f"thread {args.thread}: forked from thread {parent['thread']} "
            f"at checkpoint {parent['checkpoint_id']}"
        )
    print(
        f"{'checkpoint_id':38s} {'step':>4s} {'ran':14s} {'signal':13s} {'next':24s} {'sub':>3s} pose (x, z)"
    )
    for r in rows:
        x, z = (r.pose[5], r.pose[7]) if len(r.pose) == 8 else (float("nan"), float("nan"))
        print(
            f"{r.checkpoint_id:38s} {r.step:4d} {r.phase:14s} {r.signal or '-':13s} {r.node or '-':24s} "
            f"{r.sub_instruction:3d} ({x:6.2f}, {z:6.2f})"
        )
    return 0


def _parse_sets(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        try:
            out[key] = json.loads(raw)
        except json.JSONDecodeError:
            out[key] = raw
    return out


def cmd_fork(args: argparse.Namespace) -> int:
    from evals.agent import build_runner, spec_of_thread, trace_file
    from graph.state import STATE_KEYS, validate_updates

    try:
        updates = _parse_sets(args.set or [])
        unknown = sorted(set(updates) - STATE_KEYS)
        if unknown:
            raise ValueError(f"unknown state keys {unknown}; known: {', '.join(sorted(STATE_KEYS))}")
        validate_updates(updates)  # the types, before anything is loaded (the runner checks again)
    except ValueError as exc:
        return _fail(f"bad --set: {exc}")
    _setup_otel(args)
    with _open_store(args.db, must_exist=True) as store:
        spec = spec_of_thread(store, args.thread)
        runner, _ = build_runner(spec, store, trace_path=trace_file(_trace_base(args.db), args.new_thread))
        out = runner.fork(args.thread, args.checkpoint, updates, args.new_thread)
        _print_summary(_summary(args.new_thread, dict(out)), args.json)
    return 0


def _print_tree(spans: list[Any]) -> None:
    """The span tree of a trace: episode -> step -> subgraph -> node -> calls, in start order."""
    by_id = {s.span_id: s for s in spans if s.span_id}
    children: dict[str | None, list[Any]] = {}
    for s in spans:
        parent = s.parent_id if s.parent_id in by_id else None
        children.setdefault(parent, []).append(s)
    for kids in children.values():
        kids.sort(key=lambda s: s.started_unix_s)

    def show(s: Any, depth: int) -> None:
        pad = "  " * depth
        status = "" if s.ok else f"  ERROR {s.error}"
        if s.is_call:
            extra = (
                ", ".join(f"{k}={v}" for k, v in s.attrs.items()) if s.kind == "llm" else ", ".join(s.inputs)
            )
            print(f"{pad}{s.tool:{max(1, 48 - len(pad))}s} {s.duration_ms:9.2f} ms{status}  {extra[:60]}")
        else:
            label = s.tool if s.kind != "node" else f"{s.subgraph}.{s.tool}"
            print(f"{pad}{label}  {s.duration_ms:.1f} ms{status}")
        for c in children.get(s.span_id, []):
            show(c, depth + 1)

    for root in children.get(None, []):
        show(root, 0)


def cmd_trace(args: argparse.Namespace) -> int:
    from evals.agent import trace_file
    from graph import tracing

    path = trace_file(_trace_base(args.db), args.thread)
    if not path.exists():
        return _fail(f"no trace for thread {args.thread!r} (expected {path})")
    spans = tracing.read_jsonl(path)
    if args.step is not None:
        # the step's spans and everything inside them (a recovery's inner steps included)
        keep = {s.span_id for s in spans if s.step == args.step}
        grew = True
        while grew:
            more = {s.span_id for s in spans if s.parent_id in keep and s.span_id not in keep}
            keep |= more
            grew = bool(more)
        spans = [s for s in spans if s.span_id in keep or (s.span_id is None and s.step == args.step)]
    if args.summary:
        stats = tracing.tool_summary(spans)
        if args.json:
            print(json.dumps(stats))
        else:
            print(f"{'tool':48s} {'count':>6s} {'total_ms':>10s} {'p50_ms':>8s} {'p95_ms':>8s}")
            for tool, st in sorted(stats.items(), key=lambda kv: -kv[1]["total_ms"]):
                cnt, tot, p50, p95 = st["count"], st["total_ms"], st["p50_ms"], st["p95_ms"]
                print(f"{tool:48s} {cnt:6d} {tot:10.1f} {p50:8.2f} {p95:8.2f}")
        return 0
    if args.json:
        print(json.dumps([s.to_json() for s in spans]))
        return 0
    _print_tree(spans)
    return 0


def _graph_show(args: argparse.Namespace) -> int:
    if args.json:
        args.format = "json"
    return cmd_graph(args)


def _topology_arg(args: argparse.Namespace) -> Any:
    from graph.nodes import default_topology
    from graph.topology import load_topology

    topo = default_topology()
    return load_topology(args.topology, topo) if getattr(args, "topology", None) else topo


def cmd_graph(args: argparse.Namespace) -> int:
    from evals.agent import library_for
    from graph.topology import check_topology

    topo = _topology_arg(args)
    library = library_for(topo)
    if args.graph_command == "check":
        problems = check_topology(topo, library)
        reach = topo.reachable(library)
        unreachable = [sg for sg in topo.subgraphs if sg not in reach]
        if args.json:
            print(
                json.dumps(
                    {
                        "ok": not problems,
                        "problems": problems,
                        "unreachable": unreachable,
                        "topology": topo.as_dict(),
                    }
                )
            )
        elif problems:
            print("invalid topology:\n  " + "\n  ".join(problems))
        else:
            n = sum(len(v) for v in topo.subgraphs.values())
            note = f" ({', '.join(unreachable)} never entered)" if unreachable else ""
            print(f"topology ok: {len(topo.subgraphs)} subgraphs, {n} nodes{note}")
        return 1 if problems else 0
    if args.graph_command == "nodes":
        return _graph_nodes(topo, library, args.json)
    if args.format == "json":
        print(json.dumps(topo.describe(library), indent=2))
        return 0
    from graph.drawing import draw

    text = draw(topo, library, args.format, args.out)
    if text is not None:
        print(text)
    return 0


def _graph_nodes(topo: Any, library: NodeLibrary, as_json: bool) -> int:
    used: dict[str, list[str]] = {}
    for sg, chain in topo.subgraphs.items():
        for n in chain:
            used.setdefault(n, []).append(sg)
    rows = [
        {**spec.as_dict(), "subgraphs": used.get(name, [])} for name, spec in sorted(library.nodes.items())
    ]
    if as_json:
        print(json.dumps(rows))
        return 0
    for r in rows:
        where = ", ".join(r["subgraphs"]) or "(unused)"
        print(f"{r['name']}  [{where}]  {r['module']}")
        print(f"    {r['doc']}")
        print(f"    reads:  {', '.join(r['reads']) or '-'}")
        print(f"    writes: {', '.join(r['writes']) or '-'}")
        extra = [f"{k}: {', '.join(r[k])}" for k in ("fresh", "takes", "gives", "emits") if r[k]]
        if extra:
            print("    " + "; ".join(extra))
    return 0


def cmd_map(args: argparse.Namespace) -> int:
    from evals.agent import inspect_runner, load_run_episodes, spec_of_thread
    from evals.mapview import draw_thread_map
    from graph.perception.profiles import profile_uses_odometry

    with _open_store(args.db, must_exist=True) as store:
        runner = inspect_runner(store, args.thread)
        spec = spec_of_thread(store, args.thread)
        episode = next((e for e in load_run_episodes(spec) if e.episode_id == spec.episode_id), None)
        out = Path(
            args.out
            or f"runs/{''.join(c if c.isalnum() or c in '-_.' else '_' for c in args.thread)}_map.png"
        )
        info = draw_thread_map(
            runner,
            store,
            args.thread,
            out,
            step=args.step,
            episode=episode,
            agent_world=profile_uses_odometry(spec.profile),
        )
    if args.json:
        print(json.dumps(info))
    else:
        print(
            f"wrote {info['png']} (thread {args.thread}, step {info['step']}, "
            f"checkpoint {info['checkpoint_id']})"
        )
    return 0


def register(sub: Any) -> None:
    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--db",
            default=DEFAULT_DB,
            help="checkpoint store: an SQLite file path, or a postgresql://user:pw@host:port/db URL "
            "(postgres extra) (default %(default)s)",
        )
        p.add_argument("--json", action="store_true", help="print the result as JSON")

    def otel(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--otel-endpoint",
            metavar="URL",
            help="also export every trace span to this OTLP/HTTP collector (base URL; otel extra); "
            "default: the OTEL_EXPORTER_OTLP_ENDPOINT environment, if set",
        )

    p = sub.add_parser("run", help="run one episode of the agent with checkpoints")
    p.add_argument("--episodes", help="R2R-CE episode file (default: generated val_unseen houses)")
    p.add_argument("--episode", required=True, type=_episode_id, help="episode id (an integer)")
    p.add_argument("--thread", required=True, help="thread id: the name of this run in the database")
    p.add_argument(
        "--split",
        default="val_unseen",
        choices=("train", "val_seen", "val_unseen", "test"),
        help="split of the generated episodes (default %(default)s; ignored with --episodes)",
    )
    p.add_argument("--profile", default="mono", choices=("oracle", "hybrid", "mono", "models"))
    p.add_argument(
        "--topology",
        metavar="FILE",
        help="TOML/YAML file editing the graph topology (its plugins are imported); the thread records "
        "it, so resume, fork, history and trace need no flag",
    )
    p.add_argument("--max-actions", type=int, help="action budget (default: the paper's 150)")
    p.add_argument("--rerun", metavar="FILE.rrd", help="write a rerun recording of every step")
    p.add_argument(
        "--checkpoint-every",
        choices=("step", "node"),
        default="step",
        help="one checkpoint per decision step (default) or per node (debugging)",
    )
    from evals.commands.eval import add_episode_parser_options

    add_episode_parser_options(p)
    common(p)
    otel(p)
    p.set_defaults(func=_guard(cmd_run))

    p = sub.add_parser("resume", help="finish an interrupted thread exactly where it stopped")
    p.add_argument("thread")
    common(p)
    otel(p)
    p.set_defaults(func=_guard(cmd_resume))

    p = sub.add_parser("history", help="one row per checkpoint of a thread")
    p.add_argument("thread")
    common(p)
    p.set_defaults(func=_guard(cmd_history))

    p = sub.add_parser("fork", help="start a new thread from an old checkpoint with a changed state")
    p.add_argument("thread")
    p.add_argument("--checkpoint", required=True, help="checkpoint id (see lgvln history)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="state value to change (JSON)")
    p.add_argument("--thread", dest="new_thread", required=True, help="the new thread id")
    common(p)
    otel(p)
    p.set_defaults(func=_guard(cmd_fork))

    p = sub.add_parser(
        "map",
        help="draw the map a thread built, from its checkpoints (with a legend)",
        description="Restores the global map of a checkpoint from the store (no environment is built) and "
        "draws obstacles, traversable floor with the value map, the estimated and the true trajectory, the "
        "waypoints, the goal and the agent, with a legend.",
    )
    p.add_argument("thread")
    p.add_argument("--step", type=int, help="the map after this decision step (default: the last checkpoint)")
    p.add_argument("--out", metavar="PNG", help="picture path (default runs/<thread>_map.png)")
    common(p)
    p.set_defaults(func=_guard(cmd_map))

    p = sub.add_parser(
        "trace",
        help="the span tree of a thread (episode, steps, subgraphs, nodes, calls), or per-tool timing",
    )
    p.add_argument("thread")
    p.add_argument("--step", type=int, help="only this decision step")
    p.add_argument("--summary", action="store_true", help="count, total, p50, p95 ms per tool")
    common(p)
    p.set_defaults(func=_guard(cmd_trace))

    g = sub.add_parser("graph", help="check, draw or list the graph topology and its nodes")
    gs = g.add_subparsers(dest="graph_command", metavar="COMMAND", required=True)
    topo_help = "TOML/YAML file editing the default topology (its plugins are imported)"
    c = gs.add_parser(
        "check",
        help="validate a topology: nodes, route tables against their routers' outputs, signals, reads in "
        "execution order, step values, the episode's end reachable",
    )
    c.add_argument("--topology", metavar="FILE", help=topo_help)
    c.add_argument("--json", action="store_true", help="print JSON")
    c.set_defaults(func=_guard(cmd_graph))
    s = gs.add_parser("show", help="draw the parent graph and its subgraphs, or print it as data (json)")
    s.add_argument("--topology", metavar="FILE", help=topo_help)
    s.add_argument("--format", choices=("mermaid", "ascii", "png", "json"), default="ascii")
    s.add_argument("--out", help="PNG output path (format png)")
    s.add_argument("--json", action="store_true", help="the same as --format json")
    s.set_defaults(func=_guard(_graph_show))
    n = gs.add_parser(
        "nodes", help="every registered node: reads, writes, step values, signals, subgraphs using it"
    )
    n.add_argument("--topology", metavar="FILE", help=topo_help)
    n.add_argument("--json", action="store_true", help="print JSON")
    n.set_defaults(func=_guard(cmd_graph))
