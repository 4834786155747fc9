"""The Rust global map beside the checkpoints: tiles stored content-addressed, state keeps a hash.

After each step :func:`commit_map` writes the tiles changed since the last commit into the blob
store and a manifest ``{"r,c": [blob_hash, tile_hash]}`` of every tile; the manifest's own hash
goes into the state (``map_manifest``). :func:`restore_map` rebuilds a bit-identical map from it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import rust_tools
from graph.config import AgentConfig
from graph.store import StoreError, blob_hash

if TYPE_CHECKING:
    from graph.context import RunContext
    from graph.store import CheckpointStore

MANIFEST_VERSION = 1


def new_map(config: AgentConfig) -> rust_tools.GlobalMap:
    """An empty map with the configuration's resolution, tiles, decay and height bands."""
    m = config.mapping
    return rust_tools.GlobalMap(
        resolution_m=m.resolution_m,
        tile_size=m.tile_cells,
        feature_dim=0,
        lambda_occ=m.lambda_occ,
        ground_tolerance_m=m.ground_tolerance_m,
        obstacle_min_m=m.obstacle_min_m,
        obstacle_max_m=m.obstacle_max_m,
        occ_hit_logodds=m.occ_hit_logodds,
    )


def commit_map(ctx: RunContext) -> str | None:
    """Stores the tiles changed since the last commit and returns the new manifest hash."""
    store = ctx.store
    if store is None:
        return None
    manifest: dict[str, list[str]] = ctx.caches.setdefault("map_manifest", {})
    changed = ctx.world_map.snapshot_changed()
    items = []
    for (tr, tc), tile_hash, data in changed:
        raw = bytes(data)
        digest = blob_hash(raw)
        items.append((digest, raw))
        manifest[f"{tr},{tc}"] = [digest, tile_hash]
    if items:
        store.put_blobs(items)
    return store.put_json({"version": MANIFEST_VERSION, "tiles": manifest})


def restore_map(ctx: RunContext, store: CheckpointStore, manifest_hash: str | None) -> None:
    """Replaces ``ctx.world_map`` with the map of a manifest (an empty map when None)."""
    ctx.world_map = new_map(ctx.config)
    ctx.caches["map_manifest"] = {}
    if manifest_hash is None:
        return
    doc: Any = store.get_json(manifest_hash)
    if (
        not isinstance(doc, dict)
        or doc.get("version") != MANIFEST_VERSION
        or not isinstance(doc.get("tiles"), dict)
    ):
        raise StoreError(f"map manifest {manifest_hash} is not a version-{MANIFEST_VERSION} manifest")
    tiles = []
    manifest: dict[str, list[str]] = {}
    for key, (digest, tile_hash) in doc["tiles"].items():
        tr, tc = (int(v) for v in str(key).split(","))
        tiles.append(((tr, tc), str(tile_hash), store.get_blob(str(digest))))
        manifest[str(key)] = [str(digest), str(tile_hash)]
    try:
        ctx.world_map.restore(tiles, replace=True)
    except rust_tools.SnapshotError as exc:
        raise StoreError(f"map manifest {manifest_hash}: {exc}") from exc
    ctx.world_map.snapshot_changed()  # restored tiles are already stored: nothing is dirty
    ctx.caches["map_manifest"] = manifest
