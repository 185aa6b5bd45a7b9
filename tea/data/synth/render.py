"""Rasterise a world from a pose: textured ground by inverse perspective, sky, then objects far-to-near.

Ground: every pixel below the horizon sees a known ground point (``Camera.ground_offsets``, computed once);
its ground class weights come from the world grid and its colour from tileable class textures, sampled
with ``cv2.remap`` at a mip level chosen per image row from the pixel footprint. Objects: convex parts,
painter's algorithm, back-face culling, near-plane clipping, ``cv2.fillPoly`` with sub-pixel precision.
Every pixel also gets an instance id (uint16) in the same pass, so GT masks match the image exactly.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from .camera import Camera
from .textures import LOOK, MIP_LEVELS, TEXEL_M, ground_pyramid, periodic_noise
from .trajectory import Pose
from .vocab import GROUND_CLASSES
from .world import FIRST_OBJECT_ID, STUFF_IDS, World

_SHIFT = 4  # fillPoly sub-pixel bits
_MAX_RANGE = 45.0

# Texture strength of the screen-space detail noise per object class (LOOK["detail"]: vegetation looks leafy).
_DEFAULT_DETAIL = 0.08


def _wrap(v: np.ndarray, period: int) -> np.ndarray:
    """v mod period for float32 arrays (np.mod is several times slower)."""
    p = np.float32(period)
    return v - np.floor(v * np.float32(1.0 / period)) * p


def _wrapped_cols(a: np.ndarray, start: int, width: int) -> np.ndarray:
    """``a[:, (start + arange(width)) % a.shape[1]]`` without the gather: a view when the range does not wrap."""
    period = a.shape[1]
    if start + width <= period:
        return a[:, start : start + width]
    return np.concatenate([a[:, start:], a[:, : start + width - period]], axis=1)


def clip_near(pc: np.ndarray, near: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a convex polygon (n, 3), camera coords, against z >= near."""
    out = []
    n = len(pc)
    for i in range(n):
        a, b = pc[i], pc[(i + 1) % n]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            t = (near - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out) if out else np.zeros((0, 3))


@lru_cache(maxsize=16)
def _fixed_parts(camera: Camera, scene: str, classes: tuple[str, ...], texture_seed: int) -> dict:
    """The renderer's attributes that no episode changes: ground rows and their mip bands, the class atlas, haze,
    sky, the screen-space detail noise and the far silhouette."""
    import cv2

    h, w = camera.height_px, camera.width
    fwd, lat, r0 = camera.ground_offsets
    dist = np.hypot(fwd, lat)
    # mip level per ground row from the geometric mean of the pixel footprint (centre column)
    d = fwd[:, w // 2].astype(np.float64)
    foot = np.sqrt((d / camera.fx) * (d * d / (camera.fy * camera.mount_height)))
    lev = np.clip(np.floor(np.log2(np.maximum(foot / TEXEL_M, 1e-6)) + 0.5), 0, MIP_LEVELS - 1).astype(int)
    bands: list[tuple[int, int, int]] = []  # (row_start, row_end, level), rows relative to r0
    start = 0
    for i in range(1, len(lev) + 1):
        if i == len(lev) or lev[i] != lev[start]:
            bands.append((start, i, int(lev[start])))
            start = i
    pyramids = [ground_pyramid(c, scene, texture_seed * 1000 + GROUND_CLASSES.index(c) * 7 + 1) for c in classes]
    # one atlas per mip level: the class tiles side by side, each padded by one wrapped texel so bilinear
    # sampling never bleeds into the neighbour; a single remap per band then draws every class
    atlas, tile_px = [], []
    for level in range(MIP_LEVELS):
        tiles = [cv2.copyMakeBorder(p[level], 1, 1, 1, 1, cv2.BORDER_WRAP) for p in pyramids]
        atlas.append(np.ascontiguousarray(np.hstack(tiles)))
        tile_px.append(pyramids[0][level].shape[0])
    haze_d = LOOK["haze_dist"].get(scene, LOOK["haze_dist"]["default"])
    haze_a = (1.0 - np.exp(-dist / haze_d)).astype(np.float32)[..., None]
    haze_col = np.array(LOOK["haze"].get(scene, LOOK["haze"]["default"]), np.float32)
    rng = np.random.default_rng(texture_seed + 17)
    n = periodic_noise(rng, 512, 90) * 0.6 + periodic_noise(rng, 512, 30) * 0.4
    detail = np.ascontiguousarray(cv2.resize(n, (1280, 512))[:h, :])  # periodic in x over 1280 px; scrolled with heading
    silhouette = _silhouette_profile(scene, np.random.default_rng(texture_seed + 29))
    shade = 0.85 + 0.3 * detail[:r0, :]
    return {
        "fwd": fwd, "lat": lat, "r0": r0, "bands": bands, "atlas": atlas, "tile_px": tile_px,
        "ground_ids": np.array([STUFF_IDS[c] for c in classes], np.uint16),
        "one_minus_haze": np.ascontiguousarray(1.0 - haze_a[..., 0]),
        "haze_term": np.clip(np.round(haze_a * haze_col), 0, 255).astype(np.uint8),
        "sky": _sky_image(camera, scene), "detail": detail, "detail_period": 1280, "silhouette": silhouette,
        "silhouette_img": (np.array(silhouette[1], np.float32)[None, None, :] * shade[..., None]).astype(np.uint8),
        "sky_rows": np.arange(r0, dtype=np.float32)[:, None],
    }


def _sky_image(camera: Camera, scene: str) -> np.ndarray:
    sky = LOOK["sky"]  # (zenith, horizon) BGR
    zen, hor = (np.array(c, np.float32) for c in sky.get(scene, sky["default"]))
    rows = np.arange(camera.height_px, dtype=np.float32)
    hr = camera.horizon_row
    t = np.clip((hr - rows) / max(hr, 1.0), 0.0, 1.0) ** 0.7
    img = hor[None, :] * (1 - t[:, None]) + zen[None, :] * t[:, None]
    return np.repeat(img[:, None, :], camera.width, axis=1).astype(np.uint8)


def _silhouette_profile(scene: str, rng) -> tuple[np.ndarray, tuple[int, int, int]]:
    """Elevation (radians) of distant scenery per 0.1 degree of azimuth, and its colour."""
    import cv2

    n = 3600

    def periodic(cells):
        g = rng.random(cells).astype(np.float32)
        big = np.tile(g, 3)[None, :]
        up = cv2.resize(big, (3 * n, 1), interpolation=cv2.INTER_CUBIC)[0]
        return up[n : 2 * n]
    if scene == "mountain":
        e = 0.02 + 0.16 * periodic(9) + 0.05 * periodic(40) + 0.012 * periodic(300)
        col = (140, 130, 115)
    elif scene == "forest":
        e = 0.12 + 0.12 * periodic(60) + 0.05 * periodic(400)
        col = (60, 85, 70)
    elif scene == "greenhouse":
        e = 0.015 + 0.02 * periodic(200)
        col = (90, 130, 100)
    elif scene == "village":
        steps = np.repeat(rng.uniform(0.0, 0.07, 90), 40)
        e = 0.01 + steps + 0.02 * periodic(300) * (steps > 0.02)
        col = (140, 145, 150)
    else:  # farm, garden: a far tree line
        e = 0.01 + 0.04 * periodic(50) + 0.02 * periodic(500)
        col = (95, 120, 105)
    return np.maximum(e, 0.0).astype(np.float32), col


class Renderer:
    def __init__(self, camera: Camera, world: World, texture_seed: int = 0):
        self.cam = camera
        self.world = world
        self.h, self.w = camera.height_px, camera.width
        # what depends only on the camera, the scene, its ground classes and the texture seed: shared by every
        # episode of the scene a worker renders (read-only)
        self.__dict__.update(_fixed_parts(camera, world.scene, tuple(world.classes), int(texture_seed)))
        # weights, macro brightness and the dither threshold sampled together, 4 channels per remap call
        cum = np.cumsum(world.weights, axis=-1)[..., :-1]
        stack = np.concatenate([cum, world.macro[..., None], world.dither[..., None]], axis=-1)
        self.chunks = [np.ascontiguousarray(stack[..., i : i + 4]) for i in range(0, stack.shape[-1], 4)]
        # per-instance lookups
        max_id = max([FIRST_OBJECT_ID] + list(world.instances)) + 1
        self.detail_lut = np.zeros(max_id, np.float32)
        for i, inst in world.instances.items():
            # landmarks stay close to their palette colour (the contract with colour-reading agents)
            self.detail_lut[i] = 0.04 if inst.name else LOOK["detail"].get(inst.cls, _DEFAULT_DETAIL)
        self.tan_half = math.tan(math.radians(camera.hfov_deg) / 2)
        self._index_parts()

    # ------------------------------------------------------------------ frame

    def render(self, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """BGR uint8 (h, w, 3) image and uint16 instance ids (h, w) for one pose."""
        img = self.sky.copy()
        ids = np.full((self.h, self.w), STUFF_IDS["ceiling" if self.world.scene == "greenhouse" else "sky"], np.uint16)
        start = -int(round(pose[2] * self.cam.fx)) % self.detail_period  # columns start.. wrapped: a view, or two
        noise = _wrapped_cols(self.detail, start, self.w)
        self._draw_background(img, ids, pose, start)
        self._draw_ground(img, ids, pose)
        self._draw_parts(img, ids, pose)
        self._detail(img, ids, noise)
        return img, ids

    def _draw_background(self, img, ids, pose, start: int) -> None:
        import cv2

        x, y, th = pose
        cam = self.cam
        prof, _ = self.silhouette
        az = (th + cam.column_azimuth) % (2 * math.pi)
        k = (az / (2 * math.pi) * len(prof)).astype(int) % len(prof)
        top = cam.cy - cam.fy * np.tan(prof[k] + cam.pitch)
        m = self.sky_rows >= top[None, :].astype(np.float32)
        if self.world.scene == "greenhouse":
            self._greenhouse_roof(img, th)
        sub = img[: self.r0]
        m8 = m.view(np.uint8)
        cv2.copyTo(_wrapped_cols(self.silhouette_img, start, self.w), m8, sub)  # in place: sub is contiguous
        ids[: self.r0][m] = STUFF_IDS["far_background"]

    def _greenhouse_roof(self, img, th) -> None:
        """Frame arches every 6 degrees of azimuth and two purlins: the inside of a plastic tunnel."""
        cam = self.cam
        az = (th + cam.column_azimuth) % (2 * math.pi)
        frame = (np.degrees(az) % 6.0) < 0.35
        hr = int(cam.horizon_row)
        img[:hr, frame] = (150, 155, 150)
        for e in (0.25, 0.5):
            r = int(cam.elevation_row(e))
            if 0 <= r < hr:
                img[max(0, r - 1) : r + 1, :] = (150, 155, 150)

    def _draw_ground(self, img, ids, pose) -> None:
        import cv2

        x, y, th = (float(v) for v in pose)
        c, s = math.cos(th), math.sin(th)
        X = self.fwd * np.float32(c) + self.lat * np.float32(s) + np.float32(x)
        Y = self.fwd * np.float32(s) - self.lat * np.float32(c) + np.float32(y)
        w = self.world
        inv = np.float32(1.0 / w.cell)
        gx = (X - np.float32(w.origin[0])) * inv - np.float32(0.5)
        gy = (Y - np.float32(w.origin[1])) * inv - np.float32(0.5)
        sampled = [cv2.remap(ch, gx, gy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE) for ch in self.chunks]
        sampled = [a if a.ndim == 3 else a[..., None] for a in sampled]
        S = sampled[0] if len(sampled) == 1 else np.concatenate(sampled, axis=-1)
        C = len(w.classes)
        # dithered class choice: class k with probability ~ its soft weight, from a world-anchored threshold,
        # so boundaries look like natural ragged transitions and the GT class is exactly what is drawn.
        # Channels: cumulative weights of classes 0..C-2, then macro brightness, then the threshold.
        r = S[..., C]
        k = np.zeros(X.shape, np.int32)
        for j in range(C - 1):
            k += S[..., j] < r
        out = np.empty(X.shape + (3,), np.uint8)
        for a, b, lev in self.bands:
            tile = self.tile_px[lev]
            scale = np.float32(1.0 / (TEXEL_M * 2**lev))
            tx = _wrap(X[a:b] * scale, tile) + np.float32(1.0) + (k[a:b] * (tile + 2)).astype(np.float32)
            ty = _wrap(Y[a:b] * scale, tile) + np.float32(1.0)
            out[a:b] = cv2.remap(self.atlas[lev], tx, ty, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        gain = (np.float32(0.82) + np.float32(0.36) * S[..., C - 1]) * self.one_minus_haze
        shaded = cv2.multiply(out, cv2.merge([gain, gain, gain]), dtype=cv2.CV_8U)
        img[self.r0 :] = cv2.add(shaded, self.haze_term)
        ids[self.r0 :] = self.ground_ids[k]

    def _index_parts(self) -> None:
        """Flatten every face and billboard vertex of the world into arrays, once, for vectorised projection."""
        parts = self.world.parts
        self.part_centre = np.array([p.centre for p in parts], np.float64).reshape(-1, 3)
        self.part_radius = np.array([p.radius for p in parts], np.float64)
        pts, normals = [], []
        bb_anchor, bb_outline = [], []
        n_face = 0
        n_bb = 0
        face_starts: list[int] = []
        bb_starts: list[int] = []
        self.part_polys: list[list[tuple[int, int, int, tuple]]] = []  # per part: (kind, start, end, colour)
        for p in parts:
            lst = []
            for fc in p.faces:
                lst.append((0, n_face, n_face + len(fc.pts), fc.colour, len(normals), -1))
                face_starts.append(n_face)
                pts.append(fc.pts)
                n_face += len(fc.pts)
                normals.append(fc.normal if fc.normal is not None else np.full(3, np.nan))
            for bb in p.billboards:
                lst.append((1, n_bb, n_bb + len(bb.outline), bb.colour, -1, len(bb_starts)))
                bb_starts.append(n_bb)
                bb_anchor.append(np.repeat(bb.anchor[None, :], len(bb.outline), 0))
                bb_outline.append(bb.outline)
                n_bb += len(bb.outline)
            self.part_polys.append(lst)
        self.face_pts = np.vstack(pts) if pts else np.zeros((0, 3))
        self.face_normal = np.array(normals).reshape(-1, 3)
        if pts:  # each face's mean point, one reduction for all faces
            counts = np.diff(np.append(face_starts, n_face))[:, None]
            self.face_centroid = np.add.reduceat(self.face_pts, face_starts, axis=0) / counts
        else:
            self.face_centroid = np.zeros((0, 3))
        self.bb_anchor = np.vstack(bb_anchor) if bb_anchor else np.zeros((0, 3))
        self.bb_outline = np.vstack(bb_outline) if bb_outline else np.zeros((0, 2))
        self.face_starts = np.array(face_starts, np.intp)
        self.bb_starts = np.array(bb_starts, np.intp)

    def _draw_parts(self, img, ids, pose) -> None:
        import cv2

        if not self.world.parts:
            return
        x, y, th = (float(v) for v in pose)
        cam = self.cam
        c, s = math.cos(th), math.sin(th)
        d = self.part_centre[:, :2] - np.array([x, y])
        f = d[:, 0] * c + d[:, 1] * s
        lat = d[:, 0] * s - d[:, 1] * c
        dist = np.hypot(d[:, 0], d[:, 1])
        r = self.part_radius
        # in range, in front, inside the horizontal field of view, and not smaller than about a pixel
        vis = (dist - r <= _MAX_RANGE) & (f + r >= cam.near) & (np.abs(lat) - 1.5 * r <= f * self.tan_half)
        vis &= r * cam.fx >= 0.8 * np.maximum(dist, 1e-6)
        order = np.flatnonzero(vis)
        order = order[np.argsort(-dist[order], kind="stable")]
        if len(order) == 0:
            return
        campos = np.array([x, y, cam.mount_height])
        facing = np.einsum("ij,ij->i", self.face_normal, campos[None, :] - self.face_centroid)
        front = np.isnan(facing) | (facing > 0.0)
        scale = float(1 << _SHIFT)

        def to_px(pc: np.ndarray) -> np.ndarray:  # fixed-point pixel coordinates for fillPoly
            return np.clip(np.round((cam.project_camera(pc) - 0.5) * scale), -1e7, 1e7).astype(np.int32)
        pc_f = cam.to_camera(self.face_pts, pose) if len(self.face_pts) else self.face_pts
        if len(self.bb_anchor):
            right = np.array([s, -c, 0.0])
            bpts = self.bb_anchor + self.bb_outline[:, :1] * right[None, :]
            bpts[:, 2] += self.bb_outline[:, 1]
            pc_b = cam.to_camera(bpts, pose)
        else:
            pc_b = self.bb_anchor
        safe = lambda pc: np.where(pc[:, 2:3] > cam.near, pc, np.array([0.0, 0.0, 1.0]))
        q_f = to_px(safe(pc_f)) if len(pc_f) else None
        q_b = to_px(safe(pc_b)) if len(pc_b) else None
        near = cam.near
        # per polygon: does it cross the near plane? (one vectorised reduction instead of one per polygon)
        zmin_f = np.minimum.reduceat(pc_f[:, 2], self.face_starts) if len(pc_f) else None
        zmin_b = np.minimum.reduceat(pc_b[:, 2], self.bb_starts) if len(pc_b) else None
        for pi in order:
            inst = int(self.world.parts[pi].inst)
            for kind, a, b, col, fi, bi in self.part_polys[pi]:
                if kind == 0 and not front[fi]:
                    continue
                pc = pc_f if kind == 0 else pc_b
                zmin = zmin_f[fi] if kind == 0 else zmin_b[bi]
                if zmin < near:
                    cl = clip_near(pc[a:b], near)
                    if len(cl) < 3:
                        continue
                    q = to_px(cl)
                else:
                    q = (q_f if kind == 0 else q_b)[a:b]
                cv2.fillPoly(img, [q], col, cv2.LINE_8, _SHIFT)
                cv2.fillPoly(ids, [q], inst, cv2.LINE_8, _SHIFT)

    def _detail(self, img, ids, noise) -> None:
        """Leafy/grainy screen-space detail on object pixels, scrolled with the heading (rotations look right)."""
        import cv2

        ys, xs = np.nonzero(ids[:, :: 8] >= FIRST_OBJECT_ID)
        if len(ys) == 0:
            return
        r0, r1 = int(ys.min()), int(ys.max()) + 1  # only the rows that hold objects
        sub_ids = ids[r0:r1]
        strength = self.detail_lut[np.minimum(sub_ids, len(self.detail_lut) - 1)]
        fac = np.float32(1.0) + strength * (noise[r0:r1] - np.float32(0.5)) * np.float32(2.0)
        sub = img[r0:r1]
        res = cv2.multiply(sub, cv2.merge([fac, fac, fac]), dtype=cv2.CV_8U)
        np.copyto(sub, res)
