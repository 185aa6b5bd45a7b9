"""CPU segmenter: OpenCV-contrib superpixels (SLIC family or SEEDS) merged into instance-like regions.

Pipeline: optional downscale and blur -> superpixels on Lab -> region adjacency graph with per-region mean Lab colour
and mean gradient magnitude (a cheap texture cue) -> greedy agglomerative merging of the most similar adjacent pair
while its distance is under ``merge_threshold`` (distances recomputed from merged statistics, so a region's colour
is its true mean) -> regions smaller than ``min_region_frac`` of the image are merged into their most similar
neighbour, so the masks tile the whole image -> optional cap on the region count.

Distance between adjacent regions i, j: ``||Lab_i - Lab_j|| + texture_weight * |tex_i - tex_j|`` with Lab in CIE
units (L 0..100) and tex the mean Sobel magnitude of L. Everything is deterministic: OpenCV's SLIC/SEEDS have no
randomness and ties in the merge order break on region index.
"""

from __future__ import annotations

import heapq
from typing import Annotated, Any, Literal

import numpy as np

from tea.core.params import NONNEG, ONE_UP, POS, RATIO, UNIT
from tea.segment.base import SegmenterBase, check_image, sort_segments
from tea.core.types import Segment

_ALGORITHMS = ("slic", "slico", "mslic", "seeds")
_MIN_SIDE = 64
_KEY_SEEDS = ("num_superpixels", "seeds_levels", "seeds_prior", "seeds_histogram_bins")
_KEY_SLIC = ("region_size", "ruler", "min_element_size")


class SuperpixelSegmenter(SegmenterBase):
    """Superpixels + region merging. Masks are disjoint, cover the image, sorted by area (descending). Settings:
    conf/segmenter/superpixel.yaml (``algorithm``: the cv2.ximgproc SLIC variants or SEEDS; labels of the working
    ``scale`` are upsampled by nearest neighbour; ``max_regions``: keep merging past the threshold down to this many).
    """

    name = "superpixel"
    version = 1
    poolable = True  # plain settings, CPU only: may run in tea.core.workers processes

    def __init__(
        self,
        algorithm: Literal["slic", "slico", "mslic", "seeds"] = "slic",
        region_size: Annotated[int, ONE_UP] = 12,
        ruler: Annotated[float, POS] = 10.0,
        iterations: Annotated[int, ONE_UP] = 4,
        num_superpixels: Annotated[int, ONE_UP] = 400,
        seeds_levels: Annotated[int, ONE_UP] = 4,
        seeds_prior: Annotated[int, NONNEG] = 2,
        seeds_histogram_bins: Annotated[int, ONE_UP] = 5,
        min_element_size: Annotated[int, NONNEG] = 25,
        scale: Annotated[float, RATIO] = 0.5,
        blur: Annotated[int, NONNEG] = 3,
        merge_threshold: Annotated[float, NONNEG] = 12.0,
        texture_weight: Annotated[float, NONNEG] = 0.5,
        min_region_frac: Annotated[float, UNIT] = 0.005,
        max_regions: Annotated[int, ONE_UP] | None = None,
    ) -> None:
        algorithm = str(algorithm).lower()
        if algorithm not in _ALGORITHMS:
            raise ValueError(f"superpixel algorithm must be one of {_ALGORITHMS}, got {algorithm!r}")
        if not 0.0 < float(scale) <= 1.0:
            raise ValueError(f"scale must be in (0, 1], got {scale}")
        self.algorithm = algorithm
        self.region_size = int(region_size)
        self.ruler = float(ruler)
        self.iterations = int(iterations)
        self.num_superpixels = int(num_superpixels)
        self.seeds_levels = int(seeds_levels)
        self.seeds_prior = int(seeds_prior)
        self.seeds_histogram_bins = int(seeds_histogram_bins)
        self.min_element_size = int(min_element_size)
        self.scale = float(scale)
        self.blur = int(blur)
        self.merge_threshold = float(merge_threshold)
        self.texture_weight = float(texture_weight)
        self.min_region_frac = float(min_region_frac)
        self.max_regions = None if max_regions is None else int(max_regions)

    def _key_params(self) -> dict[str, Any]:
        # only the settings the chosen algorithm reads, so unrelated edits keep the cache valid
        other = _KEY_SLIC if self.algorithm == "seeds" else _KEY_SEEDS
        return {k: v for k, v in super()._key_params().items() if k not in other}

    # ------------------------------------------------------------------ pipeline

    def labels(self, image: np.ndarray) -> np.ndarray:
        """The merged region label map, int32 (h, w), labels 0..n-1 by area descending."""
        import cv2  # lazy: cv2 contrib is heavy

        h, w = check_image(image).shape[:2]
        work = image
        ws_h, ws_w = h * self.scale, w * self.scale
        # OpenCV's SLIC crashes and SEEDS hangs on tiny images: work on at least _MIN_SIDE px per side
        up = max(1.0, _MIN_SIDE / min(ws_h, ws_w))
        ws = (max(1, round(ws_w * up)), max(1, round(ws_h * up)))
        if ws != (w, h):
            interp = cv2.INTER_AREA if up == 1.0 else cv2.INTER_LINEAR
            work = cv2.resize(image, ws, interpolation=interp)
        if self.blur > 1:
            k = self.blur | 1
            work = cv2.GaussianBlur(work, (k, k), 0)
        lab8 = cv2.cvtColor(work, cv2.COLOR_BGR2Lab)

        sp = self._superpixels(lab8)
        n = int(sp.max()) + 1

        # per-superpixel statistics in CIE units: L 0..100, a/b centred on 0
        lab = lab8.astype(np.float32)
        L = lab[..., 0] * (100.0 / 255.0)
        gx = cv2.Sobel(L, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(L, cv2.CV_32F, 0, 1, ksize=3)
        tex = cv2.magnitude(gx, gy) / 8.0  # Sobel 3x3 gain is 8: roughly L units per pixel
        flat = sp.ravel()
        stats = np.empty((n, 5), dtype=np.float64)  # count, sum L, sum a, sum b, sum tex
        stats[:, 0] = np.bincount(flat, minlength=n)
        for c, v in enumerate((L.ravel(), lab[..., 1].ravel() - 128.0, lab[..., 2].ravel() - 128.0, tex.ravel()), 1):
            stats[:, c] = np.bincount(flat, weights=v, minlength=n)

        edges = _adjacency(sp, n)
        min_count = self.min_region_frac * sp.size  # fraction of the working image == fraction of the frame
        root = _merge(stats, edges, self.merge_threshold, self.texture_weight, min_count, self.max_regions)

        out = root.astype(np.int32)[sp]
        if out.shape != (h, w):
            out = cv2.resize(out, (w, h), interpolation=cv2.INTER_NEAREST)
        # relabel 0..m-1 by final area descending (ties: smaller root first); regions lost in resizing vanish
        area = np.bincount(out.ravel(), minlength=n)
        ids = np.flatnonzero(area)
        ids = ids[np.lexsort((ids, -area[ids]))]
        lut = np.zeros(n, dtype=np.int32)
        lut[ids] = np.arange(len(ids), dtype=np.int32)
        return lut[out]

    def _segment(self, image: np.ndarray) -> list[Segment]:
        lbl = self.labels(image)
        m = int(lbl.max()) + 1
        # labels are already numbered by area descending; sort_segments keeps that and documents the contract
        return sort_segments([Segment(mask=lbl == r, score=1.0) for r in range(m)])

    def _superpixels(self, lab8: np.ndarray) -> np.ndarray:
        """Contiguous superpixel labels 0..n-1, int32 (h, w)."""
        import cv2

        h, w = lab8.shape[:2]
        if self.algorithm == "seeds":
            s = cv2.ximgproc.createSuperpixelSEEDS(
                w, h, 3, self.num_superpixels, self.seeds_levels, self.seeds_prior, self.seeds_histogram_bins, False
            )
            s.iterate(lab8, self.iterations)
        else:
            alg = {"slic": cv2.ximgproc.SLIC, "slico": cv2.ximgproc.SLICO, "mslic": cv2.ximgproc.MSLIC}[self.algorithm]
            s = cv2.ximgproc.createSuperpixelSLIC(lab8, alg, self.region_size, self.ruler)
            s.iterate(self.iterations)
            if self.min_element_size > 0:
                s.enforceLabelConnectivity(self.min_element_size)
        raw = s.getLabels().astype(np.int32, copy=False)
        # labels can have gaps (connectivity enforcement, SEEDS); make them contiguous (bincount: no sort needed)
        present = np.bincount(raw.ravel()) > 0
        if present.all():
            return raw
        lut = (np.cumsum(present) - 1).astype(np.int32)
        return lut[raw]


# --------------------------------------------------------------------------- region adjacency merging


def _adjacency(labels: np.ndarray, n: int) -> np.ndarray:
    """Unique undirected 4-neighbour label pairs (a < b), int64 (k, 2)."""
    pairs = []
    for a, b in ((labels[:, :-1], labels[:, 1:]), (labels[:-1, :], labels[1:, :])):
        d = a != b
        x, y = a[d].astype(np.int64), b[d].astype(np.int64)
        pairs.append(np.minimum(x, y) * n + np.maximum(x, y))
    keys = np.unique(np.concatenate(pairs)) if pairs else np.zeros(0, np.int64)
    return np.stack([keys // n, keys % n], axis=1)


def _merge(
    stats: np.ndarray,
    edges: np.ndarray,
    threshold: float,
    texture_weight: float,
    min_count: float,
    max_regions: int | None,
) -> np.ndarray:
    """Greedy agglomerative merging on the adjacency graph; returns each node's root. ``stats`` is updated in place
    (rows of roots hold the merged sums).

    Phase 1 merges the closest adjacent pair while its distance < threshold (or while more than ``max_regions``
    regions remain). Phase 2 merges every region smaller than ``min_count`` pixels into its closest neighbour,
    smallest first. A lazy heap with per-node versions keeps it O(E log E).
    """
    n = stats.shape[0]
    parent = np.arange(n)
    version = [0] * n
    alive = [True] * n
    nbrs: list[set[int]] = [set() for _ in range(n)]
    for a, b in edges.tolist():
        nbrs[a].add(b)
        nbrs[b].add(a)

    def feat(i: int) -> tuple[float, float, float, float]:
        c = stats[i, 0]
        return stats[i, 1] / c, stats[i, 2] / c, stats[i, 3] / c, stats[i, 4] / c

    feats = [feat(i) for i in range(n)]

    def dist(i: int, j: int) -> float:
        fi, fj = feats[i], feats[j]
        dc = ((fi[0] - fj[0]) ** 2 + (fi[1] - fj[1]) ** 2 + (fi[2] - fj[2]) ** 2) ** 0.5
        return dc + texture_weight * abs(fi[3] - fj[3])

    def union(i: int, j: int) -> int:
        # the larger region is the root (ties: lower index), so roots are stable and deterministic
        if (stats[j, 0], -j) > (stats[i, 0], -i):
            i, j = j, i
        stats[i] += stats[j]
        parent[j] = i
        alive[j] = False
        version[i] += 1
        feats[i] = feat(i)
        nbrs[j].discard(i)
        nbrs[i].discard(j)
        for k in nbrs[j]:
            nbrs[k].discard(j)
            nbrs[k].add(i)
        nbrs[i] |= nbrs[j]
        nbrs[j] = set()
        return i

    regions = n
    heap = [(dist(a, b), a, b, 0, 0) for a, b in edges.tolist()]
    heapq.heapify(heap)
    while heap:
        d, a, b, va, vb = heap[0]
        if not (alive[a] and alive[b] and version[a] == va and version[b] == vb):
            heapq.heappop(heap)
            continue
        if d >= threshold and (max_regions is None or regions <= max_regions):
            break
        heapq.heappop(heap)
        r = union(a, b)
        regions -= 1
        for k in sorted(nbrs[r]):
            x, y = (r, k) if r < k else (k, r)
            heapq.heappush(heap, (dist(x, y), x, y, version[x], version[y]))

    if min_count > 0:
        small = [(stats[i, 0], i, version[i]) for i in range(n) if alive[i] and stats[i, 0] < min_count]
        heapq.heapify(small)
        while small and regions > 1:
            c, i, v = heapq.heappop(small)
            if not alive[i] or version[i] != v or not nbrs[i]:
                continue
            j = min(nbrs[i], key=lambda k: (dist(i, k), k))
            r = union(i, j)
            regions -= 1
            if stats[r, 0] < min_count:
                heapq.heappush(small, (stats[r, 0], r, version[r]))

    root = parent  # path compression to final roots
    while not np.array_equal(root[root], root):
        root = root[root]
    return root
