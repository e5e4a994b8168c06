"""A numpy reader for a bake's `bake.splat4d` (layout: docs/caches.md, "splat4d").

Any frame decodes from two zstd blocks, its keyframe's and its own, found through the frame
index; the static block (opacity, colour, SH, material ids) is decoded once per file. Version 2
stores each frame's shapes as log-covariances (the 6 entries of log Σ; eigenvectors are the
axes, exp(eigenvalue / 2) the scales); version 1's rotation and log-scale channels still read. Frames
come out as 3DGS PLY columns (as `ply.read_vertices` gives them, in the bake's frame, which is
Blender's Z up), so a frame goes through the same attribute path as a PLY frame.

zstd comes from the `zstandard` module, which Blender bundles (and the `bpy` wheels require),
or from Python 3.14's `compression.zstd`."""

import os

import numpy as np

try:
    import zstandard as _zstd

    def _decompress(block, limit):
        """At most `limit` + 1 bytes of the block: output grows only as the stream decodes."""
        parts, got = [], 0
        with _zstd.ZstdDecompressor().stream_reader(block) as r:
            while got <= limit:
                chunk = r.read(min(1 << 20, limit + 1 - got))
                if not chunk:
                    break
                parts.append(chunk)
                got += len(chunk)
        return b"".join(parts)
except ImportError:  # pragma: no cover - Blender bundles zstandard
    try:
        from compression import zstd as _zstd314

        def _decompress(block, limit):
            return _zstd314.decompress(block)
    except ImportError:
        _decompress = None

from . import native

MAGIC = b"SPLAT4D\0"
VERSIONS = (1, 2)
HEADER = 64
CHANNEL = 24
# Channel id -> components, per layout version (2 and 3 are version 1's, 6 version 2's).
COMPS = {1: {1: 3, 2: 4, 3: 3, 4: 4, 5: 1}, 2: {1: 3, 4: 4, 5: 1, 6: 6}}
OPACITY_STEP = 1.0 / 65536.0
DC_STEP = 1.0 / 4096.0
SH_REST_STEP = 1.0 / 512.0


class Splat4dError(Exception):
    """A damaged or unsupported .splat4d; the message names the file and the field."""


def _unzigzag(z):
    return (z >> 1).astype(np.int64) ^ -(z & 1).astype(np.int64)


def _take_channel(path, raw, at, n, comps, field):
    """(n, comps) int64 of one channel at `raw[at:]` and the offset after it."""
    if at >= len(raw):
        raise Splat4dError(f"{path}: {field}: too short for {n} Gaussians")
    width = raw[at]
    at += 1
    size = width * n * comps
    if width > 4 or at + size > len(raw):
        raise Splat4dError(f"{path}: {field}: too short for {n} Gaussians (width {width})")
    planes = np.frombuffer(raw, np.uint8, size, at).reshape(comps, width, n).astype(np.uint32)
    z = np.zeros((comps, n), dtype=np.uint32)
    for b in range(width):
        z |= planes[:, b, :] << np.uint32(8 * b)
    values = np.cumsum(_unzigzag(z), axis=1)
    # The writer's predictions wrap in i32; so does the prefix sum.
    values = ((values + 2**31) % 2**32) - 2**31
    return values.T, at + size


class Splat4d:
    """An open .splat4d: header, channel table, frame index and static block read and checked."""

    def __init__(self, path):
        self.path = path
        if _decompress is None:
            raise Splat4dError(f"{path}: reading .splat4d needs zstd (the zstandard module); this Python has none")
        size = os.path.getsize(path)
        with open(path, "rb") as f:
            head = f.read(HEADER)
        if head[:8] != MAGIC:
            raise Splat4dError(f"{path}: magic: not a .splat4d file (no SPLAT4D magic)")
        if len(head) < HEADER:
            raise Splat4dError(f"{path}: header: {size} bytes; the header alone is {HEADER}")
        w = np.frombuffer(head, "<u4", 7, 8)
        version, required, _optional, n, frames, first, interval = (int(v) for v in w)
        if version not in VERSIONS:
            raise Splat4dError(f"{path}: version: version {version}; the add-on reads versions {VERSIONS}")
        if required:
            raise Splat4dError(f"{path}: required_flags: unknown required flag bits {required:#x}")
        degree, nch = head[36], head[37]
        index_at = int(np.frombuffer(head, "<u8", 1, 48)[0])
        table_end = HEADER + CHANNEL * nch
        if degree > 3 or interval == 0 or index_at < table_end or index_at + 8 * (frames + 1) != size:
            raise Splat4dError(
                f"{path}: index_offset: the header claims {frames} frames indexed at byte {index_at}, "
                f"but the file has {size} bytes (truncated or damaged)"
            )
        with open(path, "rb") as f:
            f.seek(HEADER)
            table = f.read(CHANNEL * nch)
            f.seek(index_at)
            self.offsets = [int(v) for v in np.frombuffer(f.read(8 * (frames + 1)), "<u8")] + [index_at]
        if self.offsets[0] != table_end or any(a > b for a, b in zip(self.offsets, self.offsets[1:])):
            raise Splat4dError(f"{path}: frame index: block offsets are not in order within the file")
        self.channels = []
        for k in range(nch):
            e = table[CHANNEL * k : CHANNEL * (k + 1)]
            cid, comps = e[0], e[1]
            step = float(np.frombuffer(e, "<f4", 1, 4)[0])
            if COMPS[version].get(cid) != comps or not step > 0:
                raise Splat4dError(f"{path}: channel {k}: unknown channel id {cid} ({comps} components)")
            origin = np.zeros(6)
            origin[:4] = np.frombuffer(e, "<f4", 4, 8)
            self.channels.append((cid, comps, step, origin))
        need = {1, 2, 3} if version == 1 else {1, 6}
        if not need <= {c[0] for c in self.channels}:
            raise Splat4dError(f"{path}: channels: position or shape channel missing")
        self.count, self.frames, self.first_frame, self.interval, self.sh_degree = n, frames, first, interval, degree
        self.fps = float(np.frombuffer(head, "<f4", 1, 40)[0])
        self._static = self._read_static()

    def _block(self, k, limit, field):
        with open(self.path, "rb") as f:
            f.seek(self.offsets[k])
            packed = f.read(self.offsets[k + 1] - self.offsets[k])
        try:
            raw = _decompress(packed, limit)
        except Exception as e:  # zstandard raises its own ZstdError
            raise Splat4dError(f"{self.path}: {field}: damaged zstd block ({e})") from e
        if len(raw) > limit:
            raise Splat4dError(f"{self.path}: {field}: decodes to more than the {limit} bytes it can hold")
        return raw

    def _read_static(self):
        n = self.count
        rest = (self.sh_degree + 1) ** 2 - 1
        comps = [1, 3] + ([rest * 3] if rest else []) + [1, 1]
        raw = self._block(0, sum(1 + 4 * n * c for c in comps), "static block")
        if len(raw) < n:
            raise Splat4dError(f"{self.path}: static block: too short for {n} Gaussians")
        parts, at = [], 0
        for c in comps:
            v, at = _take_channel(self.path, raw, at, n, c, "static block")
            parts.append(v)
        opacity, dc = parts[0][:, 0] * OPACITY_STEP, parts[1] * DC_STEP
        sh = parts[2] * SH_REST_STEP if rest else np.zeros((n, 0))
        return {"opacity": np.clip(opacity, 0.0, 1.0), "dc": dc, "sh": sh, "material_id": parts[-2][:, 0]}

    def _ints(self, f, key):
        n = self.count
        limit = 1 + sum(1 + 4 * n * c for _, c, _, _ in self.channels)
        raw = self._block(1 + f, limit, f"frame {f}")
        if not raw or raw[0] != (0 if key else 1):
            raise Splat4dError(f"{self.path}: frame {f}: block kind {raw[:1]!r}, expected {'key' if key else 'delta'}")
        out, at = [], 1
        for _, comps, _, _ in self.channels:
            v, at = _take_channel(self.path, raw, at, n, comps, f"frame {f}")
            out.append(v)
        return out

    def frame_columns(self, index):
        """{PLY property: float32 array} of frame `index` (0-based within the file)."""
        if not 0 <= index < self.frames:
            raise Splat4dError(f"{self.path}: frame: index {index}; the file holds {self.frames} frames")
        key = index - index % self.interval
        ints = self._ints(key, True)
        if key != index:
            ints = [(a + d + 2**31) % 2**32 - 2**31 for a, d in zip(ints, self._ints(index, False))]
        s = self._static
        cols = {}
        sh_turn = None
        for (cid, comps, step, origin), q in zip(self.channels, ints):
            v = origin[:comps] + q * step
            if cid == 1:
                cols["x"], cols["y"], cols["z"] = v[:, 0], v[:, 1], v[:, 2]
            elif cid == 3:
                for i in range(3):
                    cols[f"scale_{i}"] = v[:, i]
            elif cid == 6:
                log_scale, quat = _from_log_covariance(v)
                for i in range(3):
                    cols[f"scale_{i}"] = log_scale[:, i]
                for i in range(4):
                    cols[f"rot_{i}"] = quat[:, i]
            elif cid in (2, 4):
                norm = np.linalg.norm(v, axis=1, keepdims=True)
                v = np.where(norm > 0, v / np.maximum(norm, 1e-30), np.array([1.0, 0.0, 0.0, 0.0]))
                if cid == 2:
                    for i in range(4):
                        cols[f"rot_{i}"] = v[:, i]
                else:
                    sh_turn = v
            else:
                cols["nacc_alpha"] = v[:, 0]
        for c in range(3):
            cols[f"f_dc_{c}"] = s["dc"][:, c]
        rest = (self.sh_degree + 1) ** 2 - 1
        if rest:
            # [coeff][channel] per Gaussian, turned by each Gaussian's SH rotation.
            coeffs = s["sh"].reshape(-1, rest, 3)
            if sh_turn is not None:
                coeffs = _turn_sh(coeffs, sh_turn)
            for c in range(3):
                for k in range(rest):
                    cols[f"f_rest_{c * rest + k}"] = coeffs[:, k, c]
        alpha = np.clip(s["opacity"], 1e-7, 1.0 - 1e-7)
        cols["opacity"] = np.log(alpha / (1.0 - alpha))
        cols["material_id"] = s["material_id"].astype(np.int32)
        return {k: np.ascontiguousarray(v, dtype=np.int32 if k == "material_id" else np.float32) for k, v in cols.items()}


def _from_log_covariance(v):
    """(log-scales (n, 3), unit quaternions w x y z (n, 4)) of log-covariance entries
    [L00, L11, L22, L01, L02, L12]: the eigenvectors (made right-handed) are the axes and half the
    eigenvalues the log-scales, as the crate's `from_log_covariance`."""
    m = np.empty((len(v), 3, 3))
    for k, (i, j) in enumerate(((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))):
        m[:, i, j] = m[:, j, i] = v[:, k]
    bad = ~np.isfinite(m).all(axis=(1, 2))
    m[bad] = 0.0
    lam, axes = np.linalg.eigh(m)
    axes[np.linalg.det(axes) < 0, :, 2] *= -1
    return 0.5 * lam, _quats(axes)


def _quats(r):
    """Unit quaternions (w, x, y, z), w >= 0, of (n, 3, 3) rotation matrices (Shepperd's method)."""
    t = np.trace(r, axis1=1, axis2=2)
    cand = np.stack([t, r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]], 1)
    pick = cand.argmax(1)
    q = np.empty((len(r), 4))
    for k in range(4):
        s = pick == k
        m = r[s]
        if k == 0:
            w = 0.5 * np.sqrt(np.maximum(1 + t[s], 1e-30))
            q[s] = np.stack([w, (m[:, 2, 1] - m[:, 1, 2]) / (4 * w), (m[:, 0, 2] - m[:, 2, 0]) / (4 * w),
                             (m[:, 1, 0] - m[:, 0, 1]) / (4 * w)], 1)
        else:
            a, b, c = k - 1, k % 3, (k + 1) % 3
            x = 0.5 * np.sqrt(np.maximum(1 + m[:, a, a] - m[:, b, b] - m[:, c, c], 1e-30))
            out = np.empty((len(m), 4))
            out[:, 0] = (m[:, c, b] - m[:, b, c]) / (4 * x)
            out[:, 1 + a] = x
            out[:, 1 + b] = (m[:, a, b] + m[:, b, a]) / (4 * x)
            out[:, 1 + c] = (m[:, a, c] + m[:, c, a]) / (4 * x)
            q[s] = out
    q[q[:, 0] < 0] *= -1
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _rows(q):
    """(n, 3, 3) rotation matrices of unit quaternions (w, x, y, z)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        1,
    )


def _turn_sh(coeffs, q, chunk=4096):
    """(n, rest, 3) SH bands, each Gaussian's turned by its rotation, as the baker turns them
    (`native.sh_rotation`'s least-squares fit, batched: the basis' pseudo-inverse is shared)."""
    rest = coeffs.shape[1]
    rng = np.random.default_rng(0)
    dirs = rng.normal(size=(64, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    y = native.sh_basis(dirs)
    out = np.empty_like(coeffs)
    rows = _rows(q)
    for s in range(0, len(coeffs), chunk):
        r = rows[s : s + chunk]
        turned = native.sh_basis((dirs[None, :, :] @ r).reshape(-1, 3)).reshape(len(r), 64, -1)
        m = np.zeros((len(r), rest, rest))
        for lo, hi in ((0, 3), (3, 8), (8, 15)):
            if hi > rest:
                break
            x = np.einsum("bd,ndc->nbc", np.linalg.pinv(y[:, lo:hi]), turned[:, :, lo:hi])
            m[:, lo:hi, lo:hi] = np.transpose(x, (0, 2, 1))
        out[s : s + chunk] = np.einsum("nkc,nkj->njc", coeffs[s : s + chunk], m)
    return out


_OPEN = {}


def open_cached(path):
    """One reader per file (and modification time), so stepping frames decodes the static
    block once."""
    key = (path, os.path.getmtime(path))
    reader = _OPEN.get(key)
    if reader is None:
        _OPEN.clear()
        reader = _OPEN[key] = Splat4d(path)
    return reader
