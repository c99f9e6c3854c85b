"""The ESIM event model as a numba kernel: exact crossings, sorted output, state kept across chunks.

Model (docs/FORMAT.md, "The event model"). Per pixel, L = log(I / 255 + eps) of the uint8
gray value (with ``intensity_encoding="linear"``, of I / 255 decoded from sRGB to linear light);
between two frames L is linear in time. The reference level of a pixel is held as
``base + (up * C+ - down * C-)``: ``base`` is the pixel's L in the first frame and ``up``/``down``
are integer counts of crossings. Recomputing the level from integer counts (instead of adding
C to a float again and again) makes a pixel that comes back to an earlier level meet exactly
the same float64 level again, so a return to the starting gray value always fires: the
"tie" defect of simulators that accumulate C in floats or compare with a strict guard.

Within the interval [t0, t1] from gray L0 to L1 (L1 > L0), every level with
``level <= L1`` is crossed (``>=`` for falling signals), in order, at

    t = t0 + floor((level - L0) * ((t1 - t0) / (L1 - L0)))        integer microseconds, float64

The crossed level becomes the reference whether or not the event is emitted. An event whose
time is less than ``refractory_us`` after the last *emitted* event of its pixel is dropped
(ESIM's drop-and-advance rule). Invariant after every interval: ``ref - C- < L1 < ref + C+``.

Order of the output: by t, then by pixel index ``y * width + x``, then by emission order. An
interval's events are counting-sorted on their offset from t0; an event that lands exactly on
t1 is carried into the next interval's first bin, merged in pixel order, so the order holds
across interval and chunk boundaries and a chunked run gives the same events as a whole one.
"""

from dataclasses import dataclass

import numpy as np
from numba import njit

from eventsim.convert.config import INTENSITY_ENCODINGS
from eventsim.errors import FormatError
from eventsim.formats.checks import check_strictly_increasing

__all__ = ["EsimState", "srgb_to_linear", "log_lut", "new_state", "simulate_chunk", "flush_carry", "check_frames"]

# "Never fired": far enough below any t that t - NEVER passes every refractory test, and far
# enough above int64's minimum that the subtraction cannot overflow.
_NEVER = np.int64(-(1 << 62))


def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    """Display-encoded values ``v`` in [0, 1] decoded to linear light in [0, 1]: the sRGB transfer function (IEC 61966-2-1).

    Applied to the stored gray (BT.601 luma of the display-encoded RGB) it gives the linear light
    of a gray surface exactly and the linear luminance of a coloured one approximately (luma is
    not luminance for saturated colours): render.zarr keeps RGB at the label rate only, so the
    500 Hz gray is all the converter has.
    """
    v = np.asarray(v, np.float64)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def log_lut(log_eps: float, intensity_encoding: str = INTENSITY_ENCODINGS[0]) -> np.ndarray:
    """L = log(g / 255 + eps) for each gray level g = 0..255 (``"linear"``: log(srgb_to_linear(g / 255) + eps)): (256,) float64.

    A table because the input is uint8: one load per pixel instead of a log, and identical
    gray values give bit-identical L, which the exact-return guarantee relies on; the
    encoding changes only the table, never the kernel.
    """
    if intensity_encoding not in INTENSITY_ENCODINGS:
        raise ValueError(f"intensity_encoding must be one of {INTENSITY_ENCODINGS}, got {intensity_encoding!r}")
    value = np.arange(256, dtype=np.float64) / 255.0
    if intensity_encoding == "linear":
        value = srgb_to_linear(value)
    return np.log(value + float(log_eps))


@dataclass
class EsimState:
    """Per-pixel state carried from one chunk of frames to the next (all arrays (H * W,)).

    Attributes:
        base: L of the pixel in the first frame, float64.
        up, down: ON and OFF crossings so far (reference = base + up * C+ - down * C-), int64.
        last_t_us: time of the last emitted event, int64 (``_NEVER`` before the first).
        prev_frame: the last frame seen, (H, W) uint8; the next chunk's first interval starts there.
        prev_t_us: its time, microseconds.
        carry_pix, carry_p, n_carry: events that landed exactly on ``prev_t_us``, in pixel order,
            not yet output (they go out with the next interval's first bin).
        workspace: the kernel's event buffers, reused from chunk to chunk: first-touch page
            faults of fresh arrays cost more than the simulation itself on a small VM.
    """

    base: np.ndarray
    up: np.ndarray
    down: np.ndarray
    last_t_us: np.ndarray
    prev_frame: np.ndarray
    prev_t_us: int
    carry_pix: np.ndarray
    carry_p: np.ndarray
    n_carry: int
    workspace: list[np.ndarray]


def new_state(first_frame: np.ndarray, t_us: int, lut: np.ndarray) -> EsimState:
    """State before the first interval: reference at the first frame's L, nothing fired."""
    first = np.ascontiguousarray(first_frame, dtype=np.uint8)
    n = first.size
    return EsimState(
        base=lut[first.ravel()],
        up=np.zeros(n, np.int64),
        down=np.zeros(n, np.int64),
        last_t_us=np.full(n, _NEVER, np.int64),
        prev_frame=first.copy(),
        prev_t_us=int(t_us),
        carry_pix=np.zeros(n, np.int64),
        carry_p=np.zeros(n, np.uint8),
        n_carry=0,
        workspace=_workspace(n),
    )


def _workspace(n_pixels: int) -> list[np.ndarray]:
    # tmp, srt (packed events of one interval), out x, y, t, p (a call's events), next carry pixel, polarity
    return [
        np.empty(4 * n_pixels, np.uint64),
        np.empty(4 * n_pixels, np.uint64),
        np.empty(4 * n_pixels, np.uint16),
        np.empty(4 * n_pixels, np.uint16),
        np.empty(4 * n_pixels, np.int64),
        np.empty(4 * n_pixels, np.uint8),
        np.empty(n_pixels, np.int64),
        np.empty(n_pixels, np.uint8),
    ]


def check_frames(frames: np.ndarray, t_us: np.ndarray, prev_t_us: int | None, where: str) -> None:
    """Raise FormatError unless frames are (T, H, W) uint8 and t_us strictly increases.

    ``prev_t_us`` is the time of the frame before this chunk (None for the first chunk).
    A float array gets a specific reason (NaN, values outside 0..255) before the dtype message.
    """
    if frames.ndim != 3:
        raise FormatError(f"{where}: intensity must be (T, H, W), got shape {frames.shape}")
    if frames.dtype != np.uint8:
        if np.issubdtype(frames.dtype, np.floating):
            if np.isnan(frames).any():
                k = int(np.argmax(np.isnan(frames).reshape(len(frames), -1).any(axis=1)))
                raise FormatError(f"{where}: intensity frame {k} contains NaN")
            if frames.size and (frames.min() < 0 or frames.max() > 255):
                raise FormatError(f"{where}: intensity values outside 0..255 (min {frames.min()}, max {frames.max()})")
        raise FormatError(f"{where}: intensity has dtype {frames.dtype}, expected uint8 gray levels")
    t = np.asarray(t_us)
    if t.shape != (frames.shape[0],):
        raise FormatError(f"{where}: t_us has shape {t.shape}, expected ({frames.shape[0]},)")
    check_strictly_increasing(t, where, "t_us", before=prev_t_us)


def simulate_chunk(
    state: EsimState,
    frames: np.ndarray,
    t_us: np.ndarray,
    lut: np.ndarray,
    c_pos: np.ndarray,
    c_neg: np.ndarray,
    refractory_us: int,
    out: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """Events of the intervals from ``state.prev_frame`` through ``frames``; updates ``state``.

    Args:
        state: from :func:`new_state` or the previous call.
        frames: (F, H, W) uint8, the frames after ``state.prev_frame``.
        t_us: (F,) int64, their times, strictly increasing and after ``state.prev_t_us``.
        lut: (256,) float64 from :func:`log_lut`.
        c_pos, c_neg: ON/OFF thresholds in log units, (1,) for one value or (H * W,) per pixel.
        refractory_us: minimum spacing of a pixel's emitted events, microseconds (0 = none).
        out: x, y, t, p arrays (uint16, uint16, int64, uint8) to unpack the events into from
            index 0, instead of the workspace: views into a caller's larger arrays save a copy
            of every event. Where the events do not fit, they go to grown copies instead.

    Returns:
        dict x, y (uint16), t (int64 us), p (uint8, 1 = brighter): views into ``out``'s arrays
        or into the state's workspace, valid until the next call (copy them to keep them), with
        ``state.prev_t_us <= t < t_us[-1]``, sorted (module docstring). Events at exactly
        ``t_us[-1]`` stay in the state's carry; :func:`flush_carry` returns them at the end.
    """
    height, width = state.prev_frame.shape
    if frames.shape[1:] != (height, width):
        raise FormatError(f"frames of shape {frames.shape[1:]} after frames of shape {(height, width)}")
    if c_pos.size not in (1, height * width) or c_neg.size != c_pos.size:
        raise ValueError(f"c_pos/c_neg must have size 1 or {height * width}, got {c_pos.size}/{c_neg.size}")
    stack = np.empty((len(frames) + 1, height, width), np.uint8)
    stack[0] = state.prev_frame
    stack[1:] = frames
    times = np.concatenate([[state.prev_t_us], np.asarray(t_us, np.int64)])
    ws = state.workspace if out is None else [*state.workspace[:2], *out, *state.workspace[6:]]
    n, n_carry, *buffers = _kernel(
        stack,
        times,
        lut,
        np.ascontiguousarray(c_pos, np.float64),
        np.ascontiguousarray(c_neg, np.float64),
        np.int64(-1 if c_pos.size > 1 else 0),
        np.int64(refractory_us),
        state.base,
        state.up,
        state.down,
        state.last_t_us,
        state.carry_pix,
        state.carry_p,
        np.int64(state.n_carry),
        *ws,
    )
    state.workspace = buffers if out is None else [*buffers[:2], *state.workspace[2:6], *buffers[6:]]
    state.prev_frame = stack[-1].copy()
    state.prev_t_us = int(times[-1])
    state.n_carry = int(n_carry)
    x, y, t, p = buffers[2:6]
    return {"x": x[:n], "y": y[:n], "t": t[:n], "p": p[:n]}


def flush_carry(state: EsimState) -> dict[str, np.ndarray]:
    """The carried events at ``state.prev_t_us`` (after the last chunk), in pixel order."""
    width = state.prev_frame.shape[1]
    pix = state.carry_pix[: state.n_carry]
    out = {
        "x": (pix % width).astype(np.uint16),
        "y": (pix // width).astype(np.uint16),
        "t": np.full(pix.size, state.prev_t_us, np.int64),
        "p": state.carry_p[: state.n_carry].copy(),
    }
    state.n_carry = 0
    return out


@njit(cache=True)
def _grow(a: np.ndarray, size: int) -> np.ndarray:
    b = np.empty(size, a.dtype)
    b[: a.size] = a
    return b


@njit(cache=True, nogil=True)
def _kernel(frames, times, lut, c_pos, c_neg, c_mask, refr, base, up, down, last, carry_pix, carry_p, n_carry,
            tmp, srt, out_x, out_y, out_t, out_p, new_carry_pix, new_carry_p):
    """All intervals of ``frames`` (F + 1, H, W): per interval, the pixel pass, then the sort."""
    n_frames, height, width = frames.shape
    npix = height * width
    max_dt = 0
    for k in range(n_frames - 1):
        max_dt = max(max_dt, times[k + 1] - times[k])
    hist = np.zeros(max_dt + 1, np.int64)
    # Most crossings one pixel can make in one interval: the whole range of L over the smallest C.
    per_pixel = np.int64((lut[255] - lut[0]) / min(c_pos.min(), c_neg.min())) + 2
    # tmp: unsorted events of one interval, each packed in one uint64 (offset from t0 << 33 |
    # polarity << 32 | y << 16 | x); srt: the same sorted; out_*: the sorted chunk, unpacked. The
    # sort's scattered writes are the costliest step, and one 8-byte store per event instead of
    # four (x, y, t, p) makes it 2x faster. All are reused from call to call and grown here,
    # between the hot loops: growing an array inside a loop keeps numba from hoisting its
    # pointers and makes the loop ~8x slower.
    n_out = 0
    for k in range(n_frames - 1):
        t0 = times[k]
        dt = times[k + 1] - t0
        f0 = frames[k].ravel()
        f1 = frames[k + 1].ravel()
        q = 0
        m = 0
        ci = 0
        n_new = 0
        while True:
            q, m, ci, n_new = _pixels(
                f0, f1, width, lut, c_pos, c_neg, c_mask, refr, t0, dt, base, up, down, last,
                carry_pix, carry_p, n_carry, new_carry_pix, new_carry_p,
                tmp, hist, q, m, ci, n_new, per_pixel,
            )
            if q == npix:
                break
            tmp = _grow(tmp, 2 * tmp.size)
        if m > srt.size:
            srt = np.empty(tmp.size, np.uint64)
        if n_out + m > out_x.size:
            size = max(2 * out_x.size, n_out + m)
            out_x = _grow(out_x, size)
            out_y = _grow(out_y, size)
            out_t = _grow(out_t, size)
            out_p = _grow(out_p, size)
        _counting_sort(tmp, m, hist, dt, srt)
        _unpack(srt, m, t0, n_out, out_x, out_y, out_t, out_p)
        n_out += m
        carry_pix[:n_new] = new_carry_pix[:n_new]
        carry_p[:n_new] = new_carry_p[:n_new]
        n_carry = n_new
    return n_out, n_carry, tmp, srt, out_x, out_y, out_t, out_p, new_carry_pix, new_carry_p


@njit(cache=True, nogil=True)
def _pixels(f0, f1, width, lut, c_pos, c_neg, c_mask, refr, t0, dt, base, up, down, last,
            carry_pix, carry_p, n_carry, new_carry_pix, new_carry_p,
            tmp, hist, q_start, m, ci, n_new, per_pixel):
    """Crossings of pixels q_start.. of one interval; stops early (returning q < npix) when the
    tmp buffers might not hold the next pixel's events."""
    npix = f0.size
    cap = tmp.size
    yy = q_start // width
    xx = q_start - yy * width
    for q in range(q_start, npix):
        if m + per_pixel > cap:
            return q, m, ci, n_new
        # Events carried from the previous interval (at exactly t0) come first for this pixel.
        while ci < n_carry and carry_pix[ci] == q:
            tmp[m] = np.uint64((np.int64(carry_p[ci]) << 32) | (yy << 16) | xx)
            hist[0] += 1
            m += 1
            ci += 1
        g0 = f0[q]
        g1 = f1[q]
        if g0 != g1:  # by the invariant, a constant L crosses nothing
            l0 = lut[g0]
            l1 = lut[g1]
            cp = c_pos[q & c_mask]
            cn = c_neg[q & c_mask]
            b = base[q]
            lt = last[q]
            if l1 > l0:
                a_up = up[q]
                neg = down[q] * cn
                level = b + ((a_up + 1) * cp - neg)
                if level <= l1:
                    scale = dt / (l1 - l0)
                    while level <= l1:
                        a_up += 1
                        off = np.int64((level - l0) * scale)
                        t = t0 + off
                        if t - lt >= refr:
                            lt = t
                            if off >= dt:
                                # exactly on t1: output with the next interval, in pixel order
                                new_carry_pix[n_new] = q
                                new_carry_p[n_new] = 1
                                n_new += 1
                            else:
                                tmp[m] = np.uint64((off << 33) | (np.int64(1) << 32) | (yy << 16) | xx)
                                hist[off] += 1
                                m += 1
                        level = b + ((a_up + 1) * cp - neg)
                    up[q] = a_up
                    last[q] = lt
            else:
                a_dn = down[q]
                pos = up[q] * cp
                level = b + (pos - (a_dn + 1) * cn)
                if level >= l1:
                    scale = dt / (l0 - l1)
                    while level >= l1:
                        a_dn += 1
                        off = np.int64((l0 - level) * scale)
                        t = t0 + off
                        if t - lt >= refr:
                            lt = t
                            if off >= dt:
                                new_carry_pix[n_new] = q
                                new_carry_p[n_new] = 0
                                n_new += 1
                            else:
                                tmp[m] = np.uint64((off << 33) | (yy << 16) | xx)
                                hist[off] += 1
                                m += 1
                        level = b + (pos - (a_dn + 1) * cn)
                    down[q] = a_dn
                    last[q] = lt
        xx += 1
        if xx == width:
            xx = 0
            yy += 1
    return npix, m, ci, n_new


@njit(cache=True, nogil=True)
def _counting_sort(tmp, m, hist, dt, srt):
    """srt[:m] = tmp[:m] ordered by offset; stable, so equal times stay in pixel (then emission)
    order. ``hist`` holds the count per offset on entry and is zeroed on exit."""
    pos = 0
    for j in range(dt):
        c = hist[j]
        hist[j] = pos
        pos += c
    for i in range(m):
        v = tmp[i]
        o = np.int64(v >> np.uint64(33))
        d = hist[o]
        hist[o] = d + 1
        srt[d] = v
    hist[: dt + 1] = 0


@njit(cache=True, nogil=True)
def _unpack(srt, m, t0, start, out_x, out_y, out_t, out_p):
    """The packed events srt[:m] of the interval starting at t0 into out_*[start:start + m]."""
    for i in range(m):
        v = srt[i]
        out_x[start + i] = v & np.uint64(0xFFFF)
        out_y[start + i] = (v >> np.uint64(16)) & np.uint64(0xFFFF)
        out_p[start + i] = (v >> np.uint64(32)) & np.uint64(1)
        out_t[start + i] = t0 + np.int64(v >> np.uint64(33))
