"""Drawings of a topology: Mermaid text, ASCII, or a PNG (drawn with Pillow, no network)."""

from __future__ import annotations

import itertools
from pathlib import Path

from graph.topology import NodeLibrary, Topology


def mermaid(topo: Topology) -> str:
    """A Mermaid flowchart: the parent routes between subgraphs, each subgraph its node chain."""
    lines = ["flowchart TD", f"    START([start]) --> {topo.entry}"]
    for sg in topo.subgraphs:
        chain = topo.subgraphs.get(sg, [])
        lines.append(f"    subgraph {sg}")
        lines.append("        direction LR")
        for a, b in itertools.pairwise(chain):
            lines.append(f"        {sg}.{a}[{a}] --> {sg}.{b}[{b}]")
        if len(chain) == 1:
            lines.append(f"        {sg}.{chain[0]}[{chain[0]}]")
        lines.append("    end")
    for sg, route in topo.routes.items():
        for outcome, t in route.on.items():
            lines.append(f"    {sg} -. {outcome} .-> {t}")
    for sg in topo.subgraphs:
        if sg not in topo.routes:
            lines.append(f"    {sg} --> END([end])")
    return "\n".join(lines)


def ascii_art(topo: Topology, library: NodeLibrary) -> str:
    """Each subgraph as a chain of boxes (marked when ``library`` says it is never entered), then
    the parent routes."""
    out = []
    reach = set(topo.reachable(library))
    for sg, chain in topo.subgraphs.items():
        out.append(f"[{sg}]" + ("" if sg in reach else "  (never entered)"))
        out.append("    " + " -> ".join(f"({n})" for n in chain))
    out.append("")
    out.append(f"START -> {topo.entry}")
    for sg, route in topo.routes.items():
        table = ", ".join(f"{o}: {t}" for o, t in route.on.items())
        out.append(f"{sg} --{route.router}--> {{{table}}}")
    for sg in topo.subgraphs:
        if sg not in topo.routes:
            out.append(f"{sg} -> END")
    return "\n".join(out)


def png(topo: Topology, path: str | Path) -> Path:
    """Draws the subgraphs as rows of boxes with the parent routes listed under them."""
    from PIL import Image, ImageDraw

    box_w, box_h, gap, margin = 150, 34, 22, 20
    width = margin * 2 + max(len(c) for c in topo.subgraphs.values()) * (box_w + gap)
    row_h = box_h + 50
    height = margin * 2 + len(topo.subgraphs) * row_h + 24 * (len(topo.routes) + 2)
    img = Image.new("RGB", (width, height), "white")
    d = ImageDraw.Draw(img)
    colours = {
        "instruction": "#fef9c3",
        "initialization": "#dbeafe",
        "navigation": "#dcfce7",
        "recovery": "#fee2e2",
        "termination": "#ede9fe",
    }
    for i, sg in enumerate(topo.subgraphs):
        y = margin + i * row_h
        d.text((margin, y), sg, fill="black")
        for j, name in enumerate(topo.subgraphs.get(sg, [])):
            x = margin + j * (box_w + gap)
            d.rectangle(
                [x, y + 16, x + box_w, y + 16 + box_h], fill=colours.get(sg, "#e5e7eb"), outline="black"
            )
            d.text((x + 6, y + 26), name[:22], fill="black")
            if j:
                d.line([x - gap, y + 16 + box_h // 2, x, y + 16 + box_h // 2], fill="black", width=2)
                d.polygon(
                    [(x, y + 16 + box_h // 2), (x - 6, y + 12 + box_h // 2), (x - 6, y + 20 + box_h // 2)],
                    fill="black",
                )
    y = margin + len(topo.subgraphs) * row_h
    d.text((margin, y), "parent routes:", fill="black")
    for k, (sg, route) in enumerate(topo.routes.items()):
        d.text(
            (margin + 10, y + 20 * (k + 1)),
            f"{sg} --{route.router}--> " + ", ".join(f"{o}: {t}" for o, t in route.on.items()),
            fill="black",
        )
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    img.save(out)
    return out


def draw(topo: Topology, library: NodeLibrary, fmt: str, out: str | None) -> str | None:
    """Text for ``mermaid``/``ascii`` (returned), or writes a PNG and returns its path."""
    if fmt == "mermaid":
        return mermaid(topo)
    if fmt == "ascii":
        return ascii_art(topo, library)
    return f"wrote {png(topo, out or 'runs/graph.png')}"
