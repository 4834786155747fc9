//! The tile byte layout: [`GlobalMap::tile_bytes`], its parser, BLAKE3 hashes, snapshots and restore.

use crate::error::{ToolError, ToolResult};
use crate::mapping::{GlobalMap, Tile, TileKey};

/// Version of the tile byte layout written by [`GlobalMap::tile_bytes`].
pub const TILE_FORMAT_VERSION: u16 = 1;
const TILE_MAGIC: &[u8; 4] = b"LGTM";
const HEADER_LEN: usize = 4 + 2 + 2 + 2 + 2 + 4 + 4;

impl GlobalMap {
    /// Serialises one tile (layout version [`TILE_FORMAT_VERSION`], little-endian):
    ///
    /// ```text
    /// offset  size          field
    /// 0       4             magic "LGTM"
    /// 4       2             u16 format version (1)
    /// 6       2             u16 tile side T
    /// 8       2             u16 feature dimension D
    /// 10      2             u16 reserved (0)
    /// 12      4             i32 tile_row
    /// 16      4             i32 tile_col
    /// 20      4 T^2         f32 trav
    ///         4 T^2         f32 occ (log-odds)
    ///         T^2           u8  explored
    ///         4 T^2         u32 count
    ///         4 T^2         f32 value
    ///         4 T^2         f32 value_conf
    ///         4 T^2         f32 feature_conf
    ///         4 T^2 D       f32 feature (cell-major: the D numbers of cell 0, then cell 1, ...)
    /// ```
    pub fn tile_bytes(&self, key: TileKey) -> Option<Vec<u8>> {
        let tile = self.tiles.get(&key)?;
        let (t, d) = (self.params.tile_size, self.params.feature_dim);
        let n = t * t;
        let mut out = Vec::with_capacity(HEADER_LEN + n * (4 * 6 + 1) + 4 * n * d);
        out.extend_from_slice(TILE_MAGIC);
        out.extend_from_slice(&TILE_FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&(t as u16).to_le_bytes());
        out.extend_from_slice(&(d as u16).to_le_bytes());
        out.extend_from_slice(&0u16.to_le_bytes());
        out.extend_from_slice(&key.0.to_le_bytes());
        out.extend_from_slice(&key.1.to_le_bytes());
        let put =
            |out: &mut Vec<u8>, v: &[f32]| v.iter().for_each(|x| out.extend_from_slice(&x.to_le_bytes()));
        put(&mut out, &tile.trav);
        put(&mut out, &tile.occ);
        out.extend_from_slice(&tile.explored);
        tile.count.iter().for_each(|x| out.extend_from_slice(&x.to_le_bytes()));
        put(&mut out, &tile.value);
        put(&mut out, &tile.value_conf);
        put(&mut out, &tile.feature_conf);
        put(&mut out, &tile.feature);
        Some(out)
    }

    /// Parses bytes written by [`GlobalMap::tile_bytes`] for this map's tile size and feature
    /// dimension; any mismatch or truncation is a [`ToolError::Snapshot`].
    pub fn parse_tile(&self, bytes: &[u8]) -> ToolResult<(TileKey, Tile)> {
        let bad = |m: String| ToolError::Snapshot(m);
        if bytes.len() < HEADER_LEN || &bytes[0..4] != TILE_MAGIC {
            return Err(bad("not a map tile (bad magic or too short)".into()));
        }
        let u16_at = |o: usize| u16::from_le_bytes([bytes[o], bytes[o + 1]]);
        let i32_at = |o: usize| i32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
        let version = u16_at(4);
        if version != TILE_FORMAT_VERSION {
            return Err(bad(format!("tile format version {version}, expected {TILE_FORMAT_VERSION}")));
        }
        let (t, d) = (u16_at(6) as usize, u16_at(8) as usize);
        if t != self.params.tile_size || d != self.params.feature_dim {
            return Err(bad(format!(
                "tile of side {t} and feature_dim {d} does not fit a map of side {} and feature_dim {}",
                self.params.tile_size, self.params.feature_dim
            )));
        }
        let key = (i32_at(12), i32_at(16));
        let n = t * t;
        let expect = HEADER_LEN + n * (4 * 6 + 1) + 4 * n * d;
        if bytes.len() != expect {
            return Err(bad(format!("tile is {} bytes, expected {expect}", bytes.len())));
        }
        let mut at = HEADER_LEN;
        let mut f32s = |len: usize| {
            let v: Vec<f32> = bytes[at..at + 4 * len]
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            at += 4 * len;
            v
        };
        let trav = f32s(n);
        let occ = f32s(n);
        let mut tile = Tile::new(0, 0);
        tile.trav = trav;
        tile.occ = occ;
        let explored = bytes[at..at + n].to_vec();
        at += n;
        let count: Vec<u32> = bytes[at..at + 4 * n]
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        at += 4 * n;
        let mut f32s = |len: usize| {
            let v: Vec<f32> = bytes[at..at + 4 * len]
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            at += 4 * len;
            v
        };
        tile.value = f32s(n);
        tile.value_conf = f32s(n);
        tile.feature_conf = f32s(n);
        tile.feature = f32s(n * d);
        tile.explored = explored;
        tile.count = count;
        Ok((key, tile))
    }

    /// Content hash of tile bytes: BLAKE3, 32 bytes.
    pub fn hash_bytes(bytes: &[u8]) -> [u8; 32] {
        *blake3::hash(bytes).as_bytes()
    }

    /// The tiles changed since the previous call (or since creation / restore), as
    /// `(key, blake3 hash, bytes)` sorted by key; clears the change set.
    pub fn snapshot_changed(&mut self) -> Vec<(TileKey, [u8; 32], Vec<u8>)> {
        let mut keys: Vec<TileKey> = self.dirty.drain().collect();
        keys.sort_unstable();
        keys.into_iter().filter_map(|k| self.tile_bytes(k).map(|b| (k, Self::hash_bytes(&b), b))).collect()
    }

    /// Every tile as `(key, hash, bytes)`, sorted by key (does not touch the change set).
    pub fn snapshot_all(&self) -> Vec<(TileKey, [u8; 32], Vec<u8>)> {
        self.tile_keys()
            .into_iter()
            .filter_map(|k| self.tile_bytes(k).map(|b| (k, Self::hash_bytes(&b), b)))
            .collect()
    }

    /// Restores tiles from `(key, hash, bytes)`: each hash must match its bytes and each key the
    /// key inside the bytes, else nothing changes and a [`ToolError::Snapshot`] is returned.
    /// With `replace` the map first drops every tile (restoring all tiles of a snapshot then
    /// gives a bit-identical map); otherwise the given tiles overwrite their keys. The change
    /// set is cleared.
    pub fn restore(&mut self, tiles: &[(TileKey, [u8; 32], &[u8])], replace: bool) -> ToolResult<()> {
        let mut parsed = Vec::with_capacity(tiles.len());
        for (key, hash, bytes) in tiles {
            if Self::hash_bytes(bytes) != *hash {
                return Err(ToolError::Snapshot(format!(
                    "tile {key:?}: content hash does not match its bytes"
                )));
            }
            let (k, tile) = self.parse_tile(bytes)?;
            if k != *key {
                return Err(ToolError::Snapshot(format!("tile bytes hold key {k:?}, not {key:?}")));
            }
            parsed.push((k, tile));
        }
        if replace {
            self.tiles.clear();
        }
        self.tiles.extend(parsed);
        self.dirty.clear();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mapping::map::test_maps::{map, random_map};
    use crate::mapping::*;
    use proptest::prelude::*;
    use std::collections::HashMap;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        #[test]
        fn snapshot_restore_is_identity(seed in any::<u64>(), frames in 1usize..5) {
            let mut m = random_map(seed, frames);
            let snap = m.snapshot_changed();
            prop_assert_eq!(snap.len(), m.tile_count());
            prop_assert!(m.snapshot_changed().is_empty(), "the change set is cleared");
            let mut fresh = map(3);
            let refs: Vec<(TileKey, [u8; 32], &[u8])> = snap.iter().map(|(k, h, b)| (*k, *h, b.as_slice())).collect();
            fresh.restore(&refs, true).unwrap();
            prop_assert!(fresh == m);
            // bit-identical: the re-serialised tiles hash the same
            let again = fresh.snapshot_all();
            prop_assert_eq!(again.iter().map(|t| t.1).collect::<Vec<_>>(), snap.iter().map(|t| t.1).collect::<Vec<_>>());
        }
    }

    #[test]
    fn changed_tiles_only_and_corruption_is_detected() {
        let mut m = random_map(1, 2);
        let first = m.snapshot_changed();
        m.integrate(&[[0.01, 0.0, 0.01]], &[1.0], 0.0, Semantics::default()).unwrap();
        let second = m.snapshot_changed();
        assert_eq!(second.len(), 1);
        assert_eq!(second[0].0, (0, 0));
        // latest version of every tile restores the map
        let mut latest: HashMap<TileKey, ([u8; 32], Vec<u8>)> = HashMap::new();
        for (k, h, b) in first.into_iter().chain(second) {
            latest.insert(k, (h, b));
        }
        let refs: Vec<(TileKey, [u8; 32], &[u8])> =
            latest.iter().map(|(k, (h, b))| (*k, *h, b.as_slice())).collect();
        let mut fresh = map(3);
        fresh.restore(&refs, true).unwrap();
        assert!(fresh == m);
        // corrupt one byte: hash mismatch
        let (k, h, b) = &m.snapshot_all()[0];
        let mut bad = b.clone();
        bad[HEADER_LEN + 3] ^= 1;
        assert!(matches!(fresh.restore(&[(*k, *h, &bad)], false), Err(ToolError::Snapshot(_))));
        // consistent hash but truncated bytes
        let short = &b[..b.len() - 1];
        assert!(matches!(
            fresh.restore(&[(*k, GlobalMap::hash_bytes(short), short)], false),
            Err(ToolError::Snapshot(_))
        ));
        // wrong key
        assert!(matches!(fresh.restore(&[((99, 99), *h, b)], false), Err(ToolError::Snapshot(_))));
        assert!(fresh == m, "failed restores change nothing");
    }
}
