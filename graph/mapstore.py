"""The Rust global map beside the checkpoints: tiles stored content-addressed, state keeps a hash.

After each step :func:`commit_map` writes the tiles changed since the last commit (the map's own
change set: only dirty tiles are serialised) into the blob store under the BLAKE3 hash the Rust map
computed for them, together with a manifest ``{"r,c": tile_hash}`` of every tile, in one
transaction; the manifest's own hash goes into the state (``map_manifest``). :func:`restore_map`
rebuilds a bit-identical map from it (the Rust side checks every tile against its hash again).

A step changes a few hundred of a tile's 4096 cells, so a tile's new version is stored as a delta
against its previous version (the store's word-difference codec), and so is the manifest against
the previous manifest (zstd with the previous one as its dictionary: it grows with the map); after
:data:`DELTA_CHAIN` deltas a tile is stored whole again, so restoring a map reads at most
``DELTA_CHAIN + 1`` blobs per tile whichever step it is restored at.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple

import rust_tools
from graph.config import AgentConfig
from graph.store import StoreError, blob_hash, json_bytes

if TYPE_CHECKING:
    from graph.context import RunContext
    from graph.store import BlobStore

#: 2: one hash per tile (blob address = tile hash, BLAKE3); 1 had a separate blake2b blob hash
MANIFEST_VERSION = 2
#: versions of a tile (or of the manifest) stored as deltas after a whole one; longer chains save
#: little (a whole tile is ~3x a delta) and make a restore read more
DELTA_CHAIN = 16
#: the manifest's "tile" in the tables of stored versions
_MANIFEST_KEY = "manifest"


class _Version(NamedTuple):
    """The stored version of a tile (or manifest) the next one is a delta against."""

    digest: str
    data: bytes
    #: deltas between it and a whole version (0: stored whole)
    depth: int


def _add(
    versions: dict[str, _Version],
    key: str,
    digest: str,
    data: bytes,
    items: list[tuple[str, bytes]],
    bases: dict[str, tuple[str, bytes]],
) -> None:
    """Queues a blob as a delta against the key's previous version while the chain is short."""
    prev = versions.get(key)
    if prev is not None and prev.digest == digest:
        return  # touched but unchanged: the stored version stands
    items.append((digest, data))
    if prev is not None and prev.depth < DELTA_CHAIN:
        bases[digest] = (prev.digest, prev.data)
        versions[key] = _Version(digest, data, prev.depth + 1)
    else:
        versions[key] = _Version(digest, data, 0)


def new_map(config: AgentConfig, feature_dim: int = 0) -> rust_tools.GlobalMap:
    """An empty map with the configuration's resolution, tiles, decay and height bands
    (``feature_dim`` dense feature channels per cell; the agent keeps none)."""
    return rust_tools.GlobalMap(config.mapping.map_params(feature_dim))


def commit_map(ctx: RunContext) -> str | None:
    """Stores the tiles changed since the last commit and the new manifest (one transaction);
    returns the manifest's hash."""
    store = ctx.store
    if store is None:
        return None
    manifest = ctx.caches.map_manifest
    versions = ctx.caches.map_versions
    items: list[tuple[str, bytes]] = []
    bases: dict[str, tuple[str, bytes]] = {}
    for (tr, tc), tile_hash, data in ctx.world_map.snapshot_changed():
        key = f"{tr},{tc}"
        _add(versions, key, tile_hash, data, items, bases)
        manifest[key] = tile_hash
    doc = json_bytes({"version": MANIFEST_VERSION, "tiles": manifest})
    digest = blob_hash(doc)
    _add(versions, _MANIFEST_KEY, digest, doc, items, bases)
    # stored now, before the node returns: the writes and checkpoint naming the manifest come later
    store.put_blobs(items, bases)
    return digest


def restore_map(ctx: RunContext, store: BlobStore | None, manifest_hash: str | None) -> None:
    """Replaces ``ctx.world_map`` with the map of a manifest (an empty map when None). The
    restored tiles are the bases of the next deltas; their chain depth is not known here, so
    each one's next version is stored whole."""
    ctx.world_map, manifest = load_map(ctx.config, store, manifest_hash)
    ctx.caches.map_manifest = manifest
    versions: dict[str, _Version] = {}
    if store is not None and manifest_hash is not None:
        versions[_MANIFEST_KEY] = _Version(manifest_hash, store.get_blob(manifest_hash), DELTA_CHAIN)
        for (tr, tc), tile_hash, data in ctx.world_map.snapshot_all():
            versions[f"{tr},{tc}"] = _Version(tile_hash, data, DELTA_CHAIN)
    ctx.caches.map_versions = versions


def load_map(
    config: AgentConfig, store: BlobStore | None, manifest_hash: str | None
) -> tuple[rust_tools.GlobalMap, dict[str, str]]:
    """The map of a manifest (an empty map when None) and its ``{"r,c": tile_hash}`` table."""
    world_map = new_map(config)
    if manifest_hash is None:
        return world_map, {}
    if store is None:
        raise StoreError(f"map manifest {manifest_hash} cannot be read without a blob store")
    doc: Any = store.get_json(manifest_hash)
    if (
        not isinstance(doc, dict)
        or doc.get("version") != MANIFEST_VERSION
        or not isinstance(doc.get("tiles"), dict)
    ):
        raise StoreError(f"map manifest {manifest_hash} is not a version-{MANIFEST_VERSION} manifest")
    tiles = []
    manifest: dict[str, str] = {}
    for key, tile_hash in doc["tiles"].items():
        try:
            tr, tc = (int(v) for v in str(key).split(","))
        except ValueError as exc:
            raise StoreError(f"map manifest {manifest_hash}: bad tile key {key!r}") from exc
        tiles.append(((tr, tc), str(tile_hash), store.get_blob(str(tile_hash))))
        manifest[str(key)] = str(tile_hash)
    try:
        world_map.restore(tiles, replace=True)
    except rust_tools.SnapshotError as exc:
        raise StoreError(f"map manifest {manifest_hash}: {exc}") from exc
    world_map.snapshot_changed()  # restored tiles are already stored: nothing is dirty
    return world_map, manifest
