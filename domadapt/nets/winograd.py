"""3 x 3 convolutions by Winograd's minimal filtering, F(4 x 4, 3 x 3), for fp32 training on CPUs.

A stride-1 3 x 3 convolution computes each 4 x 4 block of its output from a 6 x 6 tile of its input. Winograd's
algorithm (Lavin and Gray, "Fast Algorithms for Convolutional Neural Networks", CVPR 2016) transforms every input
tile (``V = B^T d B``) and every filter (``U = G g G^T``) into 36 points, multiplies them point by point, summed
over the input channels (36 matrix products, one per point), and transforms the products back
(``Y = A^T M A``): 36 multiplications per output block and channel pair instead of 144, so the matrix products
do a quarter of the direct convolution's arithmetic. The backward pass is the same algorithm run backwards: the
gradient of the products goes through the same 36 matrix products, transposed, and the transforms' adjoints.

Where it pays: on a CPU without native bf16 (fp32 training, as on an AVX2-only x86 CPU) the direct convolutions
of the MDI step run close to the rate oneDNN reaches, so computing less is the way to go faster. The matrix
products run in MKL (``torch.bmm``); the transforms are memory-bound element-wise work, done by the C loops of
``winograd_kernels.c`` (compiled on first use with the system's C compiler and OpenMP, kept in
:func:`kernel_cache`, called through ``ctypes``). They read the convolution's zero padding as zeros and cut partial
blocks at the edges, and they and the matrix products write into workspaces kept from call to call, so a
convolution allocates only what the direct one does. The interpolation points are 0, +-1, +-2 and infinity, the
standard choice for F(4, 3); in fp32 the result differs from the direct convolution's by up to about 1e-5 of its
largest value (in float64 by 1e-12: the algorithm is exact but for rounding), as ``tests/test_winograd.py``
measures.

:func:`set_convolution` switches every eligible ``nn.Conv2d`` of a net (3 x 3, stride 1, no dilation, one group,
zero or no padding) to :class:`WinogradConv2d`, which has the same parameters and state dict and falls back to the
direct convolution wherever this algorithm is not the fast one: on other devices (cuDNN chooses its own
algorithms), under autocast or in another dtype than float32 (bf16 has too few digits for the transforms), and
where gradients of gradients are needed (not supported here). Where no C compiler is found, or with
``DOMADAPT_WINOGRAD_COMPILE=0``, the transforms run as eager PyTorch (the same arithmetic on padded copies,
slower, with a warning where compiling failed); float64 inputs always take that path.
"""

from __future__ import annotations

import collections
import ctypes
import functools
import hashlib
import logging
import math
import os
import platform
import shutil
import subprocess
import tempfile
import threading
import typing
from fractions import Fraction
from pathlib import Path
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["CONVOLUTIONS", "Convolution", "WinogradConv2d", "compiled_transforms", "computes_winograd",
           "set_convolution", "winograd_conv2d", "winograd_conv2d_backward"]

log = logging.getLogger(__name__)

Convolution = Literal["direct", "winograd"]
CONVOLUTIONS: tuple[str, ...] = typing.get_args(Convolution)

_F = Fraction
# F(4 x 4, 3 x 3) with the points 0, 1, -1, 2, -2 and infinity (Lavin and Gray, 2016).
_BT = ((4, 0, -5, 0, 1, 0), (0, -4, -4, 1, 1, 0), (0, 4, -4, -1, 1, 0),
       (0, -2, -1, 2, 1, 0), (0, 2, -1, -2, 1, 0), (0, 4, 0, -5, 0, 1))
_G = ((_F(1, 4), 0, 0), (_F(-1, 6), _F(-1, 6), _F(-1, 6)), (_F(-1, 6), _F(1, 6), _F(-1, 6)),
      (_F(1, 24), _F(1, 12), _F(1, 6)), (_F(1, 24), _F(-1, 12), _F(1, 6)), (0, 0, 1))
_AT = ((1, 1, 1, 1, 1, 0), (0, 1, -1, 2, -2, 0), (0, 1, 1, 4, 4, 0), (0, 1, -1, 8, -8, 1))
TILE, OUT = 6, 4  # input tile and output block sizes


def _transpose(m):
    return tuple(zip(*m))


def _combine(matrix, xs: list[torch.Tensor]) -> list[torch.Tensor]:
    """``matrix @ xs`` for a small constant matrix and a list of tensors, as sums of its non-zero terms."""
    out = []
    for row in matrix:
        acc = None
        for c, x in zip(row, xs):
            if c == 0:
                continue
            term = x if c == 1 else -x if c == -1 else x * float(c)
            acc = term if acc is None else acc + term
        out.append(acc)
    return out


def _both_axes(matrix, grid: list[list[torch.Tensor]]) -> list[torch.Tensor]:
    """``matrix @ grid @ matrix^T`` for a grid of tensors (``grid[i][j]``), flattened row by row."""
    cols = [_combine(matrix, [grid[i][j] for i in range(len(grid))]) for j in range(len(grid[0]))]
    return [t for a in range(len(matrix)) for t in _combine(matrix, [cols[j][a] for j in range(len(cols))])]


def _memory_format(channels_last: bool) -> torch.memory_format:
    return torch.channels_last if channels_last else torch.contiguous_format


def input_transform(x: torch.Tensor) -> torch.Tensor:
    """``B^T d B`` of every 6 x 6 tile (stride 4) of ``x (N, C, 4 th + 2, 4 tw + 2)``: ``(36, N th tw, C)``."""
    n, c, hp, wp = x.shape
    th, tw = (hp - 2) // OUT, (wp - 2) // OUT
    xv = x.permute(0, 2, 3, 1)
    d = [[xv[:, i:i + OUT * th:OUT, j:j + OUT * tw:OUT] for j in range(TILE)] for i in range(TILE)]
    return torch.stack(_both_axes(_BT, d)).reshape(TILE * TILE, n * th * tw, c)


def input_transform_adjoint(dv: torch.Tensor, n: int, c: int, th: int, tw: int,
                            channels_last: bool) -> torch.Tensor:
    """The adjoint of :func:`input_transform`: ``B dV B^T`` per tile, the overlapping tiles summed, as
    ``(N, C, 4 th + 2, 4 tw + 2)`` in the given memory format."""
    g = dv.view(TILE, TILE, n, th, tw, c)
    dt = _both_axes(_transpose(_BT), [[g[a, b] for b in range(TILE)] for a in range(TILE)])

    def placed(i: int, j: int) -> torch.Tensor:  # tile (t, u)'s element (i, j) on the (th + 1, tw + 1) grid
        row, col = (0, 1) if i < OUT else (1, 0), (0, 1) if j < OUT else (1, 0)
        return F.pad(dt[i * TILE + j], (0, 0, *col, *row))

    sums = []
    for r in range(OUT):  # element (r, s) of each 4 x 4 block: from its own tile and the ones above and left
        for s in range(OUT):
            acc = placed(r, s)
            if r < TILE - OUT:
                acc = acc + placed(r + OUT, s)
            if s < TILE - OUT:
                acc = acc + placed(r, s + OUT)
            if r < TILE - OUT and s < TILE - OUT:
                acc = acc + placed(r + OUT, s + OUT)
            sums.append(acc)
    y = torch.stack(sums).view(OUT, OUT, n, th + 1, tw + 1, c).permute(2, 3, 0, 4, 1, 5)
    y = y.reshape(n, OUT * (th + 1), OUT * (tw + 1), c)[:, :OUT * th + 2, :OUT * tw + 2].permute(0, 3, 1, 2)
    return y.contiguous(memory_format=_memory_format(channels_last))


def output_transform(m: torch.Tensor, bias: torch.Tensor | None, n: int, th: int, tw: int,
                     channels_last: bool) -> torch.Tensor:
    """``A^T M A`` of the products ``m (36, N th tw, K)``, plus ``bias``: the output ``(N, K, 4 th, 4 tw)``."""
    k = m.shape[-1]
    g = m.view(TILE, TILE, n, th, tw, k)
    y = torch.stack(_both_axes(_AT, [[g[a, b] for b in range(TILE)] for a in range(TILE)]))
    y = y.view(OUT, OUT, n, th, tw, k).permute(2, 3, 0, 4, 1, 5).reshape(n, OUT * th, OUT * tw, k)
    if bias is not None:
        y = y + bias
    return y.permute(0, 3, 1, 2).contiguous(memory_format=_memory_format(channels_last))


def output_transform_adjoint(dy: torch.Tensor) -> torch.Tensor:
    """The adjoint of :func:`output_transform`: ``A dY A^T`` of every 4 x 4 block, ``(36, N th tw, K)``."""
    n, k, h, w = dy.shape
    dv = dy.permute(0, 2, 3, 1)
    d = [[dv[:, r::OUT, s::OUT] for s in range(OUT)] for r in range(OUT)]
    return torch.stack(_both_axes(_transpose(_AT), d)).reshape(TILE * TILE, n * (h // OUT) * (w // OUT), k)


@functools.lru_cache(maxsize=None)
def _filter_matrix(dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """``G (x) G``, (36, 9): the filter transform of a flattened 3 x 3 filter."""
    g = torch.tensor([[float(v) for v in row] for row in _G], dtype=torch.float64)
    return torch.kron(g, g).to(dtype=dtype, device=device)


def filter_transform(w: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
    """``G g G^T`` of every filter of ``w (K, C, 3, 3)``: ``(36, C, K)`` (a transposed view of (36, K, C)), into
    ``out`` ((36, K C)) where given."""
    k, c = w.shape[:2]
    flat = w.reshape(k * c, 9)
    u = torch.mm(_filter_matrix(w.dtype, w.device), flat.t(), out=out)
    return u.view(TILE * TILE, k, c).transpose(1, 2)


def filter_transform_adjoint(du: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """The adjoint of :func:`filter_transform`: the gradient ``(K, C, 3, 3)`` of the filters from ``du (36, K,
    C)``, in the memory format of ``like``."""
    k, c = du.shape[1:]
    # (G (x) G)^T du as a (9, K C) product, read along du's rows (the (K C, 36) x (36, 9) form is 4-7x slower in
    # MKL), then laid out as the filters are
    dw = torch.mm(_filter_matrix(du.dtype, du.device).t(), du.reshape(TILE * TILE, k * c))
    out = torch.empty((k, c, 3, 3), dtype=du.dtype, device=du.device,
                      memory_format=_memory_format(_is_channels_last(like)))
    return out.copy_(dw.t().view(k, c, 3, 3))


_SOURCE = Path(__file__).with_name("winograd_kernels.c")
_I64, _PTR = ctypes.c_int64, ctypes.c_void_p
_ARGTYPES = {  # the kernels' C signatures (winograd_kernels.c): pointers, sizes and strides, then the threads
    "wg_input_transform": [_PTR] + [_I64] * 13 + [_PTR, ctypes.c_int],
    "wg_input_transform_adjoint": [_PTR] + [_I64] * 9 + [_PTR] + [_I64] * 4 + [ctypes.c_int],
    "wg_output_transform": [_PTR, _PTR] + [_I64] * 7 + [_PTR] + [_I64] * 4 + [ctypes.c_int],
    "wg_output_transform_adjoint": [_PTR] + [_I64] * 11 + [_PTR, ctypes.c_int],
}


def kernel_cache() -> Path:
    """Where the compiled kernels are kept: ``$DOMADAPT_KERNEL_CACHE``, else ``domadapt/kernels`` in the user's
    cache directory (``$XDG_CACHE_HOME``, else ``~/.cache``)."""
    if os.environ.get("DOMADAPT_KERNEL_CACHE"):
        return Path(os.environ["DOMADAPT_KERNEL_CACHE"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "domadapt" / "kernels"


def _isa_flags() -> list[str]:
    """The vector instructions to compile for: those PyTorch's own CPU kernels use in this process (so a process
    limited to AVX2 by ``ATEN_CPU_CAPABILITY`` compiles for AVX2)."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return []
    capability = torch.backends.cpu.get_cpu_capability()
    if capability.startswith("AVX512"):
        return ["-mavx2", "-mfma", "-mavx512f", "-mavx512vl", "-mavx512bw", "-mavx512dq"]
    return ["-mavx2", "-mfma"] if capability == "AVX2" else []


def build_kernels() -> ctypes.CDLL:
    """The tile transforms of ``winograd_kernels.c``, compiled (once per source, compiler and flags; kept in
    :func:`kernel_cache`) by ``$CC`` or the system's ``cc`` with OpenMP, and loaded.

    Raises:
        RuntimeError: where no C compiler is found or it fails (its first line of error output).
    """
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise RuntimeError("no C compiler found (set CC)")
    flags = ["-O3", "-fPIC", "-shared", "-fopenmp", "-fno-math-errno", *_isa_flags()]
    key = hashlib.sha256(_SOURCE.read_bytes() + "\0".join([cc, *flags]).encode()).hexdigest()[:16]
    lib = kernel_cache() / f"winograd-{key}.so"
    if not lib.exists():
        lib.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=lib.parent, prefix=lib.stem, suffix=".tmp")
        os.close(fd)
        try:
            proc = subprocess.run([cc, *flags, str(_SOURCE), "-o", tmp], capture_output=True, text=True)
            if proc.returncode:
                first = (proc.stderr.strip().splitlines() or [f"exit status {proc.returncode}"])[0]
                raise RuntimeError(f"{cc} could not compile {_SOURCE.name}: {first}")
            os.replace(tmp, lib)  # whole or not at all: a concurrent process finds one or the other
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    dll = ctypes.CDLL(str(lib))
    for name, argtypes in _ARGTYPES.items():
        getattr(dll, name).argtypes, getattr(dll, name).restype = argtypes, None
    return dll


class _Kernels:
    """Calls of the compiled tile transforms on float32 CPU tensors of any strides; each writes into a tensor given
    to it. ``ph, pw``: the convolution's zero padding, which the transforms read as zeros (no padded copy);
    ``th, tw``: tile rows and columns per image; ``row0, rows``: the part of the tile rows (counted over all images)
    that this call covers, whose ``rows * tw`` tiles the (36, rows tw, C) tensors hold."""

    def __init__(self, dll: ctypes.CDLL):
        self.dll = dll

    def input_transform(self, x, ph, pw, th, tw, row0, rows, v):
        self.dll.wg_input_transform(x.data_ptr(), *x.shape[1:], *x.stride(), ph, pw, th, tw, row0, rows, v.data_ptr(),
                                    torch.get_num_threads())
        return v

    def input_transform_adjoint(self, dv, ph, pw, th, tw, row0, rows, dx):
        self.dll.wg_input_transform_adjoint(dv.data_ptr(), *dx.shape[1:], ph, pw, th, tw, row0, rows, dx.data_ptr(),
                                            *dx.stride(), torch.get_num_threads())
        return dx

    def output_transform(self, m, bias, th, tw, row0, rows, y):
        self.dll.wg_output_transform(m.data_ptr(), None if bias is None else bias.data_ptr(), *y.shape[1:], th, tw,
                                     row0, rows, y.data_ptr(), *y.stride(), torch.get_num_threads())
        return y

    def output_transform_adjoint(self, dy, th, tw, row0, rows, dm):
        self.dll.wg_output_transform_adjoint(dy.data_ptr(), *dy.shape[1:], *dy.stride(), th, tw, row0, rows,
                                             dm.data_ptr(), torch.get_num_threads())
        return dm


class _Transforms:
    """The compiled tile transforms (:func:`build_kernels`, on first use), or ``None`` where compiling fails (no C
    compiler, for example) and the eager ones above compute the same, slower; and the workspaces.

    The compiled path writes the tiles, the transformed filters, the products and the gradients of each (the
    tile-sized ones those of a part of about :attr:`part_tiles` tiles, see :meth:`rows_per_chunk`) into six
    workspace slots, kept from call to call; only the convolution's output and its input and filter gradients are
    new tensors (see docs/hardware.md for the step's peak memory). The eager path keeps its products in two of
    them.
    """

    kept = 24  # workspaces kept: the most recently used
    part_tiles = 256  # the compiled path takes a convolution's tiles about this many at a time (see rows_per_chunk)
    chunk_bytes = 32 << 20  # and at most this many bytes of tiles per workspace

    def __init__(self):
        self.compile = os.environ.get("DOMADAPT_WINOGRAD_COMPILE", "1") != "0"  # "0": eager from the start
        self.failure: str | None = None
        self._kernels: _Kernels | None = None
        self._local = threading.local()  # workspaces per thread: two threads never share one

    @property
    def _workspaces(self) -> collections.OrderedDict[tuple, torch.Tensor]:
        if not hasattr(self._local, "workspaces"):
            self._local.workspaces = collections.OrderedDict()
        return self._local.workspaces

    def workspace(self, slot: int, shape: tuple[int, ...], like: torch.Tensor,
                  capacity: int | None = None) -> torch.Tensor:
        """Workspace ``slot`` of ``shape``, in ``like``'s dtype and device: a contiguous view of the slot's buffer
        of ``capacity`` elements (default: the shape's), one buffer per slot and capacity, the :attr:`kept` most
        recently used kept (a run's convolutions come in a few shapes; an evaluation at many image sizes would
        otherwise keep one per size)."""
        numel = math.prod(shape)
        capacity = numel if capacity is None else capacity
        key = (slot, capacity, like.dtype, like.device)
        buf = self._workspaces.get(key)
        if buf is None:
            buf = self._workspaces[key] = torch.empty(capacity, dtype=like.dtype, device=like.device)
            while len(self._workspaces) > self.kept:
                self._workspaces.popitem(last=False)
        self._workspaces.move_to_end(key)
        return buf[:numel].view(shape)

    def rows_per_chunk(self, tile_rows: int, tile_cols: int, channels: int) -> int:
        """How many tile rows one call of the compiled transforms covers: enough rows for :attr:`part_tiles`
        tiles, fewer where their tiles would pass :attr:`chunk_bytes` (at least one row), all of them where they
        are fewer; the parts as even as they go.

        Small parts are faster: a part's tiles and products stay in the cache between the transform, the matrix
        product and the transform back. At 64 channels a part of 256 tiles is 2.4 MB; the invariant model's
        convolution at 128 x 128, batch 2, was 1.2-1.4x slower in parts of 32 MiB, on a CPU with 1 MiB of L2
        cache per core and 32 MiB of L3 (docs/hardware.md). Parts of 64 tiles make the matrix products too
        short."""
        per_row = TILE * TILE * tile_cols * channels * 4
        most = max(1, min(tile_rows, -(-self.part_tiles // tile_cols), self.chunk_bytes // per_row))
        parts = -(-tile_rows // most)
        return -(-tile_rows // parts)

    def kernels(self, x: torch.Tensor) -> _Kernels | None:
        """The compiled transforms for ``x`` (float32 on the CPU), while compiling works; else ``None``."""
        if not self.compile or x.dtype != torch.float32 or x.device.type != "cpu":
            return None
        if self._kernels is None:
            try:
                self._kernels = _Kernels(build_kernels())
            except Exception as err:  # noqa: BLE001 - any build failure: the eager transforms compute the same
                first = str(err).splitlines()[0] if str(err) else ""
                self.compile, self.failure = False, f"{type(err).__name__}: {first}"
                log.warning("winograd convolution: its tile transforms could not be compiled (%s); they run eagerly "
                            "(slower)", self.failure)
                return None
        return self._kernels


_TRANSFORMS = _Transforms()


def compiled_transforms(enabled: bool | None = None) -> bool:
    """Whether the tile transforms are the compiled ones (``True`` until compiling fails once); ``enabled`` sets
    it."""
    if enabled is not None:
        _TRANSFORMS.compile = bool(enabled)
    return _TRANSFORMS.compile


def _is_channels_last(x: torch.Tensor) -> bool:
    return x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous()


class _WinogradFunction(torch.autograd.Function):
    """The valid (unpadded) 3 x 3 convolution of ``x (N, C, 4 th + 2, 4 tw + 2)`` by the eager transforms; saves
    only ``x`` and ``w``: the backward pass transforms them again rather than keeping the 2.25x larger tiles."""

    @staticmethod
    def forward(ctx, x, w, b):
        n, c, hp, wp = x.shape
        th, tw = (hp - 2) // OUT, (wp - 2) // OUT
        k, tiles, cl = w.shape[0], n * th * tw, _is_channels_last(x)
        v = input_transform(x)
        m = torch.bmm(v, filter_transform(w), out=_TRANSFORMS.workspace(0, (TILE * TILE, tiles, k), x))
        del v
        ctx.save_for_backward(x, w)
        ctx.shape = (n, c, th, tw, cl)
        ctx.has_bias = b is not None
        return output_transform(m, b, n, th, tw, cl)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, dy):
        x, w = ctx.saved_tensors
        n, c, th, tw, cl = ctx.shape
        tiles = n * th * tw
        dy = dy.contiguous(memory_format=_memory_format(cl))
        dm = output_transform_adjoint(dy)
        dx = dw = db = None
        if ctx.needs_input_grad[0]:
            dv = torch.bmm(dm, filter_transform(w).transpose(1, 2),
                           out=_TRANSFORMS.workspace(1, (TILE * TILE, tiles, c), x))
            dx = input_transform_adjoint(dv, n, c, th, tw, cl)
        if ctx.needs_input_grad[1]:  # the tiles of x again
            dw = filter_transform_adjoint(torch.bmm(dm.transpose(1, 2), input_transform(x)), w)  # (36, K, C)
        if ctx.has_bias and ctx.needs_input_grad[2]:
            db = dy.sum((0, 2, 3))
        return dx, dw, db


def _parts(total: int, step: int) -> list[tuple[int, int]]:
    """``(row0, rows)`` of each part of ``total`` tile rows taken ``step`` at a time (the last may be shorter)."""
    return [(row0, min(step, total - row0)) for row0 in range(0, total, step)]


def _tiles(slot: int, rows: int, step: int, tw: int, channels: int, like: torch.Tensor) -> torch.Tensor:
    """Workspace ``slot`` as the (36, rows tw, channels) tiles of a part, in the buffer of a whole part (``step``
    rows), which every part of the convolution reuses."""
    return _TRANSFORMS.workspace(slot, (TILE * TILE, rows * tw, channels), like, TILE * TILE * step * tw * channels)


class _CompiledWinogradFunction(torch.autograd.Function):
    """The 3 x 3 convolution of ``x (N, C, H, W)`` with zero padding ``(ph, pw)`` by the compiled transforms, which
    read the padding as zeros and cut partial blocks at the edges: no padded or cropped copies. The tiles go
    through in parts (:meth:`_Transforms.rows_per_chunk`), every tile-sized intermediate in a workspace, so a call
    allocates only what the direct convolution does (its output; in the backward pass the input and filter
    gradients), at any image size. Saves only ``x`` and ``w``."""

    @staticmethod
    def forward(ctx, x, w, b, ph, pw, kernels):
        n, c = x.shape[:2]
        k = w.shape[0]
        ho, wo, th, tw, step = _geometry(x, k, ph, pw)
        u = filter_transform(w, out=_TRANSFORMS.workspace(4, (TILE * TILE, k * c), x))
        bias = None if b is None else b.contiguous()
        y = torch.empty((n, k, ho, wo), dtype=x.dtype, memory_format=_memory_format(_is_channels_last(x)))
        for row0, rows in _parts(n * th, step):
            v = kernels.input_transform(x, ph, pw, th, tw, row0, rows, _tiles(2, rows, step, tw, c, x))
            m = torch.bmm(v, u, out=_tiles(0, rows, step, tw, k, x))
            kernels.output_transform(m, bias, th, tw, row0, rows, y)
        ctx.save_for_backward(x, w)
        ctx.padding = (ph, pw)
        ctx.kernels, ctx.has_bias = kernels, b is not None
        return y

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, dy):
        x, w = ctx.saved_tensors
        dx, dw = _compiled_backward(ctx.kernels, dy, x, w, *ctx.padding, *ctx.needs_input_grad[:2])
        db = dy.sum((0, 2, 3)) if ctx.has_bias and ctx.needs_input_grad[2] else None
        return dx, dw, db, None, None, None


def _geometry(x: torch.Tensor, k: int, ph: int, pw: int) -> tuple[int, int, int, int, int]:
    """The output's height and width, the tile rows and columns, and the tile rows per part of the compiled
    transforms' convolution of ``x`` to ``k`` channels with zero padding ``(ph, pw)``."""
    n, c, h, wd = x.shape
    ho, wo = h + 2 * ph - 2, wd + 2 * pw - 2
    th, tw = -(-ho // OUT), -(-wo // OUT)
    return ho, wo, th, tw, _TRANSFORMS.rows_per_chunk(n * th, tw, max(c, k))


def _compiled_backward(kernels: _Kernels, dy: torch.Tensor, x: torch.Tensor, w: torch.Tensor, ph: int, pw: int,
                       want_dx: bool, want_dw: bool) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    """The input and filter gradients (``None`` where not wanted) of the compiled transforms' convolution."""
    (k, c), n = w.shape[:2], x.shape[0]
    _, _, th, tw, step = _geometry(x, k, ph, pw)
    dx = dw = du = u = None
    if want_dx:
        u = filter_transform(w, out=_TRANSFORMS.workspace(4, (TILE * TILE, k * c), x))
        dx = torch.empty(x.shape, dtype=x.dtype, memory_format=_memory_format(_is_channels_last(x))).zero_()
    for row0, rows in _parts(n * th, step) if want_dx or want_dw else ():
        dm = kernels.output_transform_adjoint(dy, th, tw, row0, rows, _tiles(3, rows, step, tw, k, x))
        if want_dx:
            dv = torch.bmm(dm, u.transpose(1, 2), out=_tiles(1, rows, step, tw, c, x))
            kernels.input_transform_adjoint(dv, ph, pw, th, tw, row0, rows, dx)
        if want_dw:  # the tiles of x again
            v = kernels.input_transform(x, ph, pw, th, tw, row0, rows, _tiles(2, rows, step, tw, c, x))
            if du is None:
                du = torch.bmm(dm.transpose(1, 2), v, out=_TRANSFORMS.workspace(5, (TILE * TILE, k, c), x))
            else:
                du.baddbmm_(dm.transpose(1, 2), v)
    if want_dw:
        dw = filter_transform_adjoint(du, w)
    return dx, dw


def winograd_conv2d(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None = None,
                    padding: int | tuple[int, int] = 0) -> torch.Tensor:
    """``F.conv2d(x, weight, bias, padding=padding)`` for 3 x 3 filters by Winograd's F(4 x 4, 3 x 3): any
    height and width (partial 4 x 4 output blocks at the bottom and right edges), zero padding of any size, float
    tensors of one dtype.

    Raises:
        ValueError: on a filter that is not 3 x 3, or channel counts that do not match.
    """
    if weight.dim() != 4 or tuple(weight.shape[2:]) != (3, 3):
        raise ValueError(f"winograd_conv2d takes 3 x 3 filters, got weight of shape {tuple(weight.shape)}")
    if x.dim() != 4 or x.shape[1] != weight.shape[1]:
        raise ValueError(f"winograd_conv2d: input of shape {tuple(x.shape)} does not match filters of shape "
                         f"{tuple(weight.shape)} (N, C, H, W with C = {weight.shape[1]})")
    ph, pw = (padding, padding) if isinstance(padding, int) else padding
    h, w = x.shape[2] + 2 * ph - 2, x.shape[3] + 2 * pw - 2
    if h < 1 or w < 1:
        raise ValueError(f"winograd_conv2d: input of shape {tuple(x.shape)} with padding {(ph, pw)} is smaller "
                         f"than the 3 x 3 filter")
    kernels = _TRANSFORMS.kernels(x) if weight.dtype == x.dtype else None
    if kernels is not None and (bias is None or bias.dtype == x.dtype):
        return _CompiledWinogradFunction.apply(x, weight, bias, ph, pw, kernels)
    extra_h, extra_w = -h % OUT, -w % OUT
    fmt = _memory_format(_is_channels_last(x))
    if ph or pw or extra_h or extra_w:
        x = F.pad(x, (pw, pw + extra_w, ph, ph + extra_h)).contiguous(memory_format=fmt)
    y = _WinogradFunction.apply(x, weight, bias)
    return y[:, :, :h, :w].contiguous(memory_format=fmt) if extra_h or extra_w else y


def winograd_conv2d_backward(dy: torch.Tensor, x: torch.Tensor, weight: torch.Tensor,
                             padding: int | tuple[int, int] = 0,
                             output_mask: tuple[bool, bool, bool] | list[bool] = (True, True, True)):
    """The gradients ``(dx, dw, db)`` of ``winograd_conv2d(x, weight, bias, padding)`` for the output gradient
    ``dy``, without a graph of the forward pass (as a backward pass that keeps its own inputs calls it); the
    entries ``output_mask`` leaves out are ``None``. By the compiled transforms where the forward pass would use
    them, else by the direct convolution's backward kernel (the same gradients but for rounding)."""
    ph, pw = (padding, padding) if isinstance(padding, int) else padding
    want_dx, want_dw, want_db = output_mask
    kernels = _TRANSFORMS.kernels(x) if weight.dtype == x.dtype == dy.dtype else None
    if kernels is not None:
        dx, dw = _compiled_backward(kernels, dy, x, weight, ph, pw, want_dx, want_dw)
    elif want_dx or want_dw:
        dx, dw, _ = torch.ops.aten.convolution_backward(dy, x, weight, None, [1, 1], [ph, pw], [1, 1], False,
                                                        [0, 0], 1, [want_dx, want_dw, False])
    else:
        dx = dw = None
    return dx, dw, dy.sum((0, 2, 3)) if want_db else None


def computes_winograd(algorithm: str, device_type: str, precision: str) -> bool:
    """Whether a run with ``train.convolution: algorithm`` on ``device_type`` in ``precision`` (``"fp32"``,
    ``"bf16"``, ...) computes its eligible convolutions by Winograd (:class:`WinogradConv2d` decides per call)."""
    return algorithm == "winograd" and device_type == "cpu" and precision == "fp32"


class WinogradConv2d(nn.Conv2d):
    """An ``nn.Conv2d`` (3 x 3, stride 1, no dilation, one group, zero padding) that computes by
    :func:`winograd_conv2d` where that is the fast algorithm, and directly elsewhere (see the module's docstring).
    Its parameters and state dict are the ``nn.Conv2d``'s."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if (x.device.type != "cpu" or x.dtype != torch.float32 or self.weight.dtype != torch.float32
                or torch.is_autocast_enabled("cpu") or x.dim() != 4):
            return super().forward(x)
        return winograd_conv2d(x, self.weight, self.bias, self.padding)


def eligible(module: nn.Module) -> bool:
    """Whether ``module`` is an ``nn.Conv2d`` (the class itself) that :class:`WinogradConv2d` computes."""
    return (type(module) in (nn.Conv2d, WinogradConv2d) and module.kernel_size == (3, 3)
            and module.stride == (1, 1) and module.dilation == (1, 1) and module.groups == 1
            and module.padding_mode == "zeros" and not isinstance(module.padding, str))


def set_convolution(net: nn.Module, algorithm: Convolution) -> int:
    """Compute the eligible 3 x 3 convolutions of ``net`` by ``algorithm`` (``"direct"``: ``nn.Conv2d``;
    ``"winograd"``: :class:`WinogradConv2d`); parameters, buffers and hooks stay as they are.

    Returns:
        How many convolutions were eligible.

    Raises:
        ValueError: on an unknown algorithm.
    """
    if algorithm not in CONVOLUTIONS:
        raise ValueError(f"unknown convolution algorithm {algorithm!r}; choose one of {', '.join(CONVOLUTIONS)}")
    cls = WinogradConv2d if algorithm == "winograd" else nn.Conv2d
    count = 0
    for module in net.modules():
        if eligible(module):
            module.__class__ = cls
            count += 1
    return count
