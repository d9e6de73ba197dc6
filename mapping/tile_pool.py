"""The cells of a `mapping.grid.LogOddsGrid`, held in tiles of TILE x TILE by id: float32 log-odds
and two counts (hits, misses) a cell, CHUNK_TILES tiles to an anonymous memory mapping of their own."""

from __future__ import annotations

import mmap

import numpy as np

TILE_SHIFT = 8              # tiles of 256 x 256 cells: 512 KB each, 12.8 m a side at 0.05 m
TILE = 1 << TILE_SHIFT
CHUNK_TILES = 1024          # tiles to a mapping of their own (512 MB of address space), and to a call of the update


class TilePool:
    """Tiles of TILE x TILE cells by id: log-odds (float32), hit and miss counts, CHUNK_TILES of
    them to a mapping of their own. The system gives a page only where a cell is first written
    (a tile allocated and never written costs nothing), and takes a dropped tile's pages back at
    once (malloc would keep freed blocks for reuse: the process would stay as large as its grid)."""

    def __init__(self, count_dtype=np.uint16):
        self.count_dtype = np.dtype(count_dtype)
        self.chunks: list = []  # (buffer, log_odds (CHUNK_TILES, TILE, TILE), hits, misses); None once dropped
        self.live: list = []    # tiles not dropped, per chunk
        self.size = 0           # ids handed out

    def add(self, n: int) -> np.ndarray:
        """n new zero tiles -> their ids (n,) int32."""
        ids = np.arange(self.size, self.size + n, dtype=np.int32)
        self.size += n
        while len(self.chunks) * CHUNK_TILES < self.size:
            self.chunks.append(self._new_chunk())
            self.live.append(0)
        for c, n_new in zip(*np.unique(ids // CHUNK_TILES, return_counts=True)):
            self.live[c] += int(n_new)
        return ids

    def _new_chunk(self):
        cells = CHUNK_TILES * TILE * TILE
        counts = cells * self.count_dtype.itemsize
        buffer = mmap.mmap(-1, 4 * cells + 2 * counts, flags=mmap.MAP_PRIVATE)
        shape = (CHUNK_TILES * TILE, TILE)  # a tile's rows after another's
        return (buffer, np.frombuffer(buffer, np.float32, cells).reshape(shape),
                np.frombuffer(buffer, self.count_dtype, cells, offset=4 * cells).reshape(shape),
                np.frombuffer(buffer, self.count_dtype, cells, offset=4 * cells + counts).reshape(shape))

    def chunk(self, c: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The log-odds, hits and misses (CHUNK_TILES * TILE, TILE) of tiles c * CHUNK_TILES onwards."""
        return self.chunks[c][1:]

    def cells(self, tile: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The log-odds, hits and misses (TILE, TILE) of `tile`, views."""
        c, k = divmod(int(tile), CHUNK_TILES)
        return tuple(a[k * TILE:(k + 1) * TILE] for a in self.chunks[c][1:])

    def drop(self, tile: int) -> None:
        """Give `tile`'s pages back (its cells read zero after), and its chunk's once all of them are."""
        c, k = divmod(int(tile), CHUNK_TILES)
        buffer, *arrays = self.chunks[c]
        self.live[c] -= 1
        if self.live[c] == 0:
            self.chunks[c] = None
            return
        if hasattr(buffer, "madvise"):
            offset = 0
            for a in arrays:
                tile_bytes = a.nbytes // CHUNK_TILES
                buffer.madvise(mmap.MADV_DONTNEED, offset + k * tile_bytes, tile_bytes)
                offset += a.nbytes

    def widened(self) -> "TilePool":
        """The same tiles with uint32 counts, a chunk at a time."""
        wide = TilePool(np.uint32)
        wide.size, wide.live = self.size, list(self.live)
        for chunk in self.chunks:
            new = None if chunk is None else wide._new_chunk()
            if chunk is not None:
                for a, b in zip(new[1:], chunk[1:]):
                    a[...] = b
            wide.chunks.append(new)
        return wide

    @property
    def cell_bytes(self) -> int:
        """Bytes a cell: float32 log-odds and two counts."""
        return 4 + 2 * self.count_dtype.itemsize

    @property
    def nbytes(self) -> int:
        """Bytes of the tiles not dropped."""
        return sum(self.live) * TILE * TILE * self.cell_bytes
