"""The fast lane of the façade: one validation pass, one call of the compiled core
(:mod:`geomfit._core`), a result whose derived fields are computed on first access.

The NumPy generic path (:func:`geomfit.fit` with ``backend="numpy"``) is the definition of
every method; the kernels reproduce it (the test suite compares u to 1e-9 and the status
over batch shapes, weights, ragged, degenerate and failing problems).  This module only
marshals arrays: what a kernel computes is in ``native/include/geomfit`` (docs/native.md).
The extension is imported on first use, so ``import geomfit`` stays cheap.
"""

from __future__ import annotations

import math

import numpy as np

from ._validation import as_point_cov, as_points, as_start, as_weights
from .errors import InvalidParameterError, ShapeError
from .result import ConicFit, FundamentalFit
from .result import Ellipse as _Ellipse

__all__ = ["NATIVE_METHODS", "BACKENDS", "check_backend", "has_kernel", "fit_conic_native"]

#: method name -> kernel id in native/include/geomfit/methods/registry.hpp (MethodId)
_METHOD_IDS = {
    "ls": 0, "taubin": 1, "hyper_ls": 2, "fns": 3, "ml": 4, "iterative_reweight": 5,
    "renormalization": 6, "hyper_renormalization": 7, "heiv": 8, "pgn": 9,
    "direct_ellipse": 10, "guaranteed_ellipse": 11,
}
#: the conic methods that have a native kernel (backend="auto" uses it)
NATIVE_METHODS = ("ls", "taubin", "hyper_ls", "fns", "ml", "heiv", "pgn", "iterative_reweight",
                  "renormalization", "hyper_renormalization", "direct_ellipse",
                  "guaranteed_ellipse")
#: options each kernel understands (any other option: the NumPy path)
_KERNEL_OPTIONS = {
    "fns": ("init", "stabilized", "safeguard"),
    "ml": ("init", "inner", "stabilized", "safeguard"),
    "heiv": ("init", "safeguard"),
    "pgn": ("init", "safeguard"),
    "guaranteed_ellipse": ("starts",),
}
_NATIVE_SET = frozenset(NATIVE_METHODS)
_INIT = {"taubin": 0, "hyper_ls": 1}
_INNER = {"fns": 0, "heiv": 1, "pgn": 2}
_STARTS = {"best": 0, "all": 1}
BACKENDS = ("auto", "native", "numpy")

_core = None


def core():
    """The compiled module (imported on first use)."""
    global _core
    if _core is None:
        import os

        path = os.environ.get("GEOMFIT_CORE")
        if path:  # another build of the extension (tools/sanitize.sh: ASan/UBSan)
            import importlib.machinery
            import importlib.util

            loader = importlib.machinery.ExtensionFileLoader("geomfit._core", path)
            spec = importlib.util.spec_from_file_location("geomfit._core", path, loader=loader)
            mod = importlib.util.module_from_spec(spec)
            loader.exec_module(mod)
        else:
            from . import _core as mod

        if mod.REC_COLUMNS[0] != _REC:
            raise ImportError(f"geomfit._core at {mod.__file__} is another version of the "
                              "extension (rebuild it: pip install -e .)")
        _core = mod
    return _core


def check_backend(backend) -> str:
    if backend not in BACKENDS:
        raise InvalidParameterError(f"backend must be one of {BACKENDS}, got {backend!r}")
    return backend


def check_threads(n_threads) -> int:
    """``None`` (all cores) -> 0 for the kernel; else a positive integer."""
    if n_threads is None:
        return 0
    if isinstance(n_threads, bool) or not isinstance(n_threads, (int, np.integer)) or n_threads < 1:
        raise InvalidParameterError(f"n_threads must be None or a positive integer, got {n_threads!r}")
    return int(n_threads)


def has_kernel(model, method: str, options: dict, normalize_data) -> bool:
    """Whether ``fit(model, ..., method, **options)`` can run on a native kernel."""
    if type(model) is not (_CONIC or _conic_model_type()) or method not in _NATIVE_SET:
        return False
    if not options and normalize_data is None:
        return True
    if normalize_data is not None:  # an explicit choice of coordinates: the generic path
        return False
    allowed = _KERNEL_OPTIONS.get(method, ())
    for key, val in options.items():
        if key not in allowed:
            return False
        if key == "init" and val not in _INIT:
            return False
        if key == "inner" and val not in _INNER:
            return False
        if key == "starts" and val not in _STARTS:
            return False
    return True


def _conic_model_type():
    global _CONIC
    if _CONIC is None:
        from .models.conic import ConicModel

        _CONIC = ConicModel
    return _CONIC


_CONIC = None
_OFFSETS: dict[tuple[int, int], np.ndarray] = {}


def _offsets(p: int, n: int) -> np.ndarray:
    key = (p, n)
    off = _OFFSETS.get(key)
    if off is None:
        off = np.arange(p + 1, dtype=np.int64) * n
        off.flags.writeable = False
        if len(_OFFSETS) > 64:
            _OFFSETS.clear()
        _OFFSETS[key] = off
    return off


def _points(data) -> np.ndarray:
    if type(data) is np.ndarray and data.dtype == np.float64 and data.ndim >= 2 and data.shape[-1] == 2:
        return data if data.flags.c_contiguous else np.ascontiguousarray(data)
    return as_points(data, 2)


def fit_conic_ragged(model, sets, method, *, weights, cov, tol, max_iter, options,
                     n_threads, hyperaccurate=False) -> ConicFit:
    """Point sets of different sizes (a list of (N_i, 2) arrays) fitted as one batch, each
    on its own points (offsets into one array, no padding: every problem gives bitwise the
    result it gives alone); residuals come back padded with NaN to (B, max N_i), as on the
    NumPy path."""
    if cov is not None and np.ndim(cov) > 2:
        raise ShapeError("with point sets of different sizes, cov must be one (d, d) matrix")
    arrs = [as_points(p, 2) for p in sets]
    lengths = np.array([a.shape[0] for a in arrs], dtype=np.int64)
    x = np.ascontiguousarray(np.concatenate(arrs, axis=0))
    off = np.zeros(len(arrs) + 1, dtype=np.int64)
    np.cumsum(lengths, out=off[1:])
    wf = None
    if weights is not None:
        if not isinstance(weights, (list, tuple)) or len(weights) != len(arrs):
            raise ShapeError("with point sets of different sizes, weights must be a list too")
        wf = np.ascontiguousarray(np.concatenate(
            [as_weights(w, (int(n),)) for w, n in zip(weights, lengths)]))
    cf = None
    if cov is not None:
        cf = np.ascontiguousarray(np.broadcast_to(as_point_cov(cov, (x.shape[0],), 2), (x.shape[0], 2, 2)))
    opts = _options(options)
    want_xhat = method == "ml"
    rec, ints, resid, xhat, n_not_ok = (_core or core()).fit_conic(
        x, off, wf, cf, None, _METHOD_IDS[method], float(model.f0), tol, max_iter, *opts,
        want_xhat, hyperaccurate, True, n_threads,
    )
    b, nmax = len(arrs), int(lengths.max())
    pad = np.full((b, nmax), np.nan)
    mask = np.arange(nmax)[None, :] < lengths[:, None]
    pad[mask] = resid
    xpad = np.full((b, nmax, 2), np.nan)
    xpad[mask] = x
    wpad = np.zeros((b, nmax))
    wpad[mask] = 1.0 if wf is None else wf
    xhpad = None
    if xhat is not None:
        xhpad = np.full((b * nmax, 2), np.nan)
        xhpad[mask.reshape(-1)] = xhat
    cpad = None if cf is None else np.broadcast_to(as_point_cov(cov, (b, nmax), 2), (b, nmax, 2, 2)).reshape(-1, 2, 2)
    return _result(method, model, n_not_ok, hyperaccurate,
                   (rec, ints, pad.reshape(-1), xhpad, (b,), nmax, xpad, wpad.reshape(-1), cpad),
                   (x, off, wf, cf, float(model.f0), n_threads))


def _options(options) -> tuple:
    if not options:
        return _DEFAULT_OPTS
    return (_INIT.get(options.get("init", "taubin"), 0), bool(options.get("stabilized", False)),
            bool(options.get("safeguard", True)), _INNER.get(options.get("inner", "fns"), 0),
            _STARTS.get(options.get("starts", "best"), 0))


def fit_conic_native(model, data, method, *, weights, cov, tol, max_iter, u0, options,
                     n_threads, hyperaccurate=False) -> ConicFit:
    """:func:`geomfit.fit` of a :class:`~geomfit.ConicModel` on a native kernel
    (arguments already checked by the façade, but for the arrays)."""
    x = _points(data)
    bshape = x.shape[:-2]
    npts = x.shape[-2]
    u0a, bshape = as_start(u0, 6, bshape)
    p = math.prod(bshape)
    if x.shape[:-2] != bshape:
        x = np.ascontiguousarray(np.broadcast_to(x, bshape + (npts, 2)))
    xf = x.reshape(p * npts, 2)
    wf = None
    if weights is not None:
        wf = np.ascontiguousarray(np.broadcast_to(as_weights(weights, x.shape[:-1]), bshape + (npts,))).reshape(-1)
    cf = None
    if cov is not None:
        cf = np.ascontiguousarray(np.broadcast_to(as_point_cov(cov, x.shape[:-1], 2), bshape + (npts, 2, 2))).reshape(-1, 2, 2)
    u0f = None if u0a is None else np.ascontiguousarray(np.broadcast_to(u0a, bshape + (6,))).reshape(p, 6)
    off = _offsets(p, npts)
    f0 = float(model.f0)
    want_xhat = method == "ml"
    c = _core or core()
    opts = _options(options)
    rec, ints, resid, xhat, n_not_ok = c.fit_conic(
        xf, off, wf, cf, u0f, _METHOD_IDS[method], f0, tol, max_iter, *opts, want_xhat,
        hyperaccurate, len(xf) <= EAGER_RESIDUAL_POINTS, n_threads,
    )
    return _result(method, model, n_not_ok, hyperaccurate,
                   (rec, ints, resid, xhat, bshape, npts, x, wf, cf),
                   (xf, off, wf, cf, f0, n_threads))


_DEFAULT_OPTS = (0, False, True, 0, 0)


def fit_conic_prepared(model, x: np.ndarray, w: np.ndarray, method: str, tol: float = 1e-10,
                       max_iter: int = 100) -> NativeConicFit:
    """``fit_conic(x, method, weights=w, errors="nan", f0=model.f0)`` on the kernel for a
    caller that made the arrays itself (the ellipse detector's padded batches): ``x`` a
    float64 C-contiguous (P, N, 2) batch, ``w`` float64 C-contiguous (P, N) weights >= 0,
    a native ``method``, default options, every core.  The same kernel call as
    :func:`fit_conic_native` without the checks and copies of the façade (the arrays are
    kept by the result: the caller must not change them); a batch of more than
    ``EAGER_RESIDUAL_POINTS`` points gets its residuals on first access, as there (the
    peak memory of large images)."""
    bshape = x.shape[:-2]
    npts = x.shape[-2]
    p = math.prod(bshape)
    xf = x.reshape(p * npts, 2)
    wf = w.reshape(-1)
    off = _offsets(p, npts)
    f0 = float(model.f0)
    rec, ints, resid, xhat, n_not_ok = (_core or core()).fit_conic(
        xf, off, wf, None, None, _METHOD_IDS[method], f0, tol, max_iter, *_DEFAULT_OPTS, method == "ml",
        False, len(xf) <= EAGER_RESIDUAL_POINTS, 0,
    )
    return _result(method, model, n_not_ok, False, (rec, ints, resid, xhat, bshape, npts, x, wf, None),
                   (xf, off, wf, None, f0, 0))


def ellipse_check(res):
    """For :func:`geomfit.fit_ellipse`: where ``res`` is a native result in which every
    usable fit is a real ellipse, the ``ellipse_fallback`` mask (all False); else None."""
    raw = _raw_of(res.__dict__)
    if raw is None:
        return None
    rec, ints, bshape = raw[0], raw[1], raw[4]
    if rec.shape[0] == 1:
        st, kind = int(ints[0, 0]), rec[0, 23]
        if st <= 1 and kind != 0.0:
            return None
        return np.zeros(bshape, dtype=bool)
    usable = ints[:, 0] <= 1
    if np.any(usable & (rec[:, 23] != 0.0)):
        return None
    return np.zeros(bshape, dtype=bool)


#: (the columns of the kernel's packed outputs ``rec`` and ``ints``:
#: native/include/geomfit/conic_fit.hpp, RecCol and IntCol)


class NativeConicFit(ConicFit):
    """A :class:`~geomfit.ConicFit` from a native kernel: its fields are views of the
    kernel's packed outputs; the ellipse, the covariance and the method's extras are made
    on first access (a single fit is a few microseconds)."""

    @property
    def ellipse(self):
        """Centre, semi-axes, angle and type, computed by the kernel from the fit in
        normalized coordinates and the similarity (see :attr:`ConicFit.ellipse`)."""
        d = self.__dict__
        e = d.get("_ellipse")
        if e is None:
            if _raw_of(d) is None:  # (made by dataclasses.replace: fields given)
                e = ConicFit.ellipse.func(self)
            else:
                e = self._native_ellipse()
            d["_ellipse"] = e
        return e

    def _native_ellipse(self):
        rec, bshape = self._raw[0], self._raw[4]
        if not bshape:
            vals = (rec[0, 18:20], rec[0, 20:22], rec[0, 22, ...], np.array(int(rec[0, 23])))
        else:
            vals = (rec[:, 18:20].reshape(bshape + (2,)), rec[:, 20:22].reshape(bshape + (2,)),
                    rec[:, 22].reshape(bshape), rec[:, 23].astype(np.int64).reshape(bshape))
        val = object.__new__(_Ellipse)
        val.__dict__.update(center=vals[0], semi_axes=vals[1], angle=vals[2], conic_type=vals[3])
        return val

    def __getattr__(self, name):
        raw = _raw_of(self.__dict__)
        if raw is None:
            raise AttributeError(name)
        if name == "_raw":
            return raw
        rec, ints, resid, xhat, bshape, npts, x, wf, cf = raw
        if name in _CORE_FIELDS:
            self._core_fields()
            return self.__dict__[name]
        if name == "_extra":
            val = {"u_norm": rec[:, 6:12].reshape(bshape + (6,)),
                   "norm": rec[:, 12:15].reshape(bshape + (3,)),
                   # (geomfit.schema.n_points; kept by replace())
                   "n_points": _count_points(x, wf, bshape, npts)}
            more = self.__dict__.get("_extra_more")
            if more is not None:  # fit_ellipse's entries (ellipse_check)
                val.update(more)
                val["unrestricted_u"] = self.u
                ok = np.asarray(self.ok)
                val["unrestricted_type"] = np.where(ok, self.ellipse.conic_type, 5)
            if self.__dict__.get("_hyper"):
                val["uncorrected_u"] = rec[:, 24:30].reshape(bshape + (6,))
                val["hyperaccurate"] = True
            flags = ints[:, 2]
            if (flags & 3).any():  # (F_UNREPRESENTABLE, F_WEIGHTS_RESCALED)
                val["unrepresentable"] = (flags & 1).astype(bool).reshape(bshape)
            if xhat is not None:
                xh = xhat.reshape(bshape + (npts, 2))
                val["x_hat"] = xh
                val["reprojection_error"] = _reprojection(x, xh, wf, cf, bshape, npts)
        else:
            raise AttributeError(name)
        self.__dict__[name] = val
        return val

    def __getitem__(self, idx):
        """Select problems (:meth:`ConicFit.__getitem__`), keeping the kernel's ellipse (a
        recomputation in Python could differ from it in the last bit).  Where the batch's
        covariances are not made yet, the selection's are made on its first use, of its
        problems only (:meth:`_cov_rows`: the same numbers, each problem's covariance
        depending on its own points alone)."""
        d = self.__dict__
        if "normalized_cov" in d or "_cov_fn" in d or _raw_of(d) is None or self.status.ndim == 0:
            sub = super().__getitem__(idx)
        else:
            rows = np.arange(self.status.size).reshape(self.status.shape)[idx]
            sub = type(self)(
                u=self.u[idx], method=self.method, status=self.status[idx], n_iter=self.n_iter[idx],
                cost=self.cost[idx], residuals=self.residuals[idx], sigma=self.sigma[idx], model=self.model,
                _cov_fn=self._cov_rows(rows),
                _extra={k: (v[idx] if isinstance(v, np.ndarray) and v.ndim else v) for k, v in self._extra.items()},
            )
        e = self.ellipse
        val = object.__new__(_Ellipse)
        val.__dict__.update(center=e.center[idx], semi_axes=e.semi_axes[idx], angle=e.angle[idx],
                            conic_type=e.conic_type[idx])
        sub.__dict__["_ellipse"] = val
        return sub

    def _core_fields(self):
        """u, status, n_iter, cost, sigma and residuals as views of the packed outputs (0-d
        for one problem), all made at the first access of any (a single fit returns
        without making them)."""
        d = self.__dict__
        rec, ints, resid, _, bshape, npts = self._raw[:6]
        if resid is None:  # (a big batch: computed now, the same numbers as in the fit)
            xf, off, wf, cf, f0, n_threads = self._core_args
            resid = core().conic_residuals(xf, off, wf, cf, rec, ints, f0, n_threads)
        if not bshape:
            d["u"] = rec[0, 0:6]
            d["status"] = ints[0, 0, ...]
            d["n_iter"] = ints[0, 1, ...]
            d["cost"] = rec[0, 15, ...]
            d["sigma"] = rec[0, 16, ...]
            d["residuals"] = resid
        else:
            d["u"] = rec[:, 0:6].reshape(bshape + (6,))
            d["status"] = ints[:, 0].reshape(bshape)
            d["n_iter"] = ints[:, 1].reshape(bshape)
            d["cost"] = rec[:, 15].reshape(bshape)
            d["sigma"] = rec[:, 16].reshape(bshape)
            d["residuals"] = resid.reshape(bshape + (npts,))

    def _cov_fn(self):
        # (the ConicFit field, as a method: covariances on first use, nothing made per fit;
        # a value given to dataclasses.replace or set by __setstate__ shadows it)
        return self._native_cov()

    def _cov_rows(self, rows: np.ndarray):
        """A function giving the normalized covariances of the problems ``rows`` (an int
        array of any shape: the result has its shape + (6, 6)), from copies of their inputs
        (the batch's own arrays are not kept)."""
        xf, off, wf, cf, f0, n_threads = self._core_args
        rec, ints = self._raw[0], self._raw[1]
        r = rows.reshape(-1)
        lens = off[r + 1] - off[r]
        if wf is not None and r.size and off.size > 1 and off[1] > 0 and bool((np.diff(off) == off[1]).all()):
            # (problems of one length, e.g. padded batches: each cut after its last point of
            # non-zero weight, as conic_cov_one skips zero-weight points: the same numbers)
            nz = wf.reshape(off.size - 1, -1)[r] != 0
            last = nz.shape[1] - np.argmax(nz[:, ::-1], axis=1)
            lens = np.where(nz.any(1), last, lens)
        sub_off = np.zeros(r.size + 1, dtype=np.int64)
        np.cumsum(lens, out=sub_off[1:])
        at = np.repeat(off[r] - sub_off[:-1], lens) + np.arange(int(sub_off[-1]))
        args = (np.ascontiguousarray(xf[at]), sub_off, None if wf is None else np.ascontiguousarray(wf[at]),
                None if cf is None else np.ascontiguousarray(cf[at]), np.ascontiguousarray(rec[r]),
                np.ascontiguousarray(ints[r]), f0, n_threads)
        shape = rows.shape + (6, 6)
        return lambda: core().conic_cov(*args).reshape(shape)

    def _native_cov(self):
        xf, off, wf, cf, f0, n_threads = self._core_args
        rec, ints = self._raw[0], self._raw[1]
        nc = core().conic_cov(xf, off, wf, cf, rec, ints, f0, n_threads)
        return nc.reshape(self._raw[4] + (6, 6))

    def __getstate__(self):
        for f in ("u", "status", "n_iter", "cost", "residuals", "sigma", "_extra"):
            getattr(self, f)
        state = dict(self.__dict__)
        nc = self.normalized_cov
        for key in ("_raw", "_packed", "_core_args"):
            state.pop(key, None)
        state["_cov_fn"] = None
        state["normalized_cov"] = nc
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)


_QUICK_ERRORS = frozenset(("raise", "warn", "nan"))
_F64 = np.dtype(np.float64)
_I64 = np.int64
#: columns of the kernel's packed per-problem record (checked against the extension's
#: REC_COLUMNS when it is loaded)
_REC = 24
#: points of a batch up to which the kernels keep the residuals of their fits; a bigger
#: batch gets them on first access (computed again, the same numbers: its outputs then
#: stay smaller than its input)
EAGER_RESIDUAL_POINTS = 1 << 16
_empty = np.empty
_new = object.__new__
_CORE_FIELDS = frozenset(("u", "status", "n_iter", "cost", "sigma", "residuals"))


def _quick_threads(n_threads) -> int:
    """The kernels' thread count for the fast lanes: 0 (all cores) for None, the count for
    a positive int, -1 for anything else (the full path then checks it)."""
    if n_threads is None:
        return 0
    return n_threads if type(n_threads) is int and n_threads >= 1 else -1


def quick_conic(points, method, model, tol, max_iter, errors, n_threads):
    """The fast lane of :func:`geomfit.fit_conic` for its commonest call (a float64 array,
    no weights, covariances or options): every check the full path makes, in a few
    comparisons; None where the call needs the full path (which then checks everything
    and raises what it must)."""
    if (points.dtype is not _F64 or not points.flags.c_contiguous or points.ndim < 2
            or points.shape[-1] != 2 or type(method) is not str or method not in _NATIVE_SET
            or type(errors) is not str or errors not in _QUICK_ERRORS or type(tol) is not float
            or not (0.0 < tol < math.inf) or type(max_iter) is not int or max_iter < 1):
        return None
    nthr = 0 if n_threads is None else _quick_threads(n_threads)
    if nthr < 0:
        return None
    if points.ndim == 2:  # one problem (the common case: no reshape, cached offsets)
        bshape = ()
        npts = points.shape[0]
        xf = points
        off = _OFFSETS.get((1, npts))
        if off is None:
            off = _offsets(1, npts)
    else:
        bshape = points.shape[:-2]
        npts = points.shape[-2]
        p = math.prod(bshape)
        xf = points.reshape(p * npts, 2)
        off = _offsets(p, npts)
    f0 = model.f0
    c = _core or core()
    if method == "ml":  # (with the corrected points)
        rec, ints, resid, xhat, n_not_ok = c.fit_conic(
            xf, off, None, None, None, _METHOD_IDS[method], f0, tol, max_iter, 0, False, True,
            0, 0, True, False, len(xf) <= EAGER_RESIDUAL_POINTS, nthr,
        )
    else:  # (the outputs in one array made here, cheaper than exported from the extension:
        # rec (P, _REC), then ints (P, 3) as int64, then the residuals (T); views on first use)
        p = len(off) - 1
        t = len(xf)
        buf = _empty((_REC + 3) * p + (t if t <= EAGER_RESIDUAL_POINTS else 0))
        n_not_ok = c.fit_conic_into(xf, off, _METHOD_IDS[method], f0, tol, max_iter, nthr, buf)
        return _result(method, model, n_not_ok, False, None, (xf, off, None, None, f0, nthr),
                       (buf, p, bshape, npts, points))
    return _result(method, model, n_not_ok, False,
                   (rec, ints, resid, xhat, bshape, npts, points, None, None),
                   (xf, off, None, None, f0, nthr))


def _count_points(x, wf, bshape, npts) -> np.ndarray:
    """(bshape) int64: the points of each problem with non-zero weight and finite
    coordinates (a NON_FINITE problem counts its finite points; padding has weight 0)."""
    x = np.asarray(x)
    fin = np.isfinite(x[..., 0]) & np.isfinite(x[..., 1])
    if wf is not None:
        fin &= np.asarray(wf).reshape(bshape + (npts,)) > 0
    elif fin.all():
        return np.full(bshape, npts, dtype=np.int64)
    return np.sum(np.broadcast_to(fin, bshape + (npts,)), axis=-1, dtype=np.int64)


def _result(method, model, n_not_ok, hyper, raw, core_args, packed=None) -> NativeConicFit:
    """A NativeConicFit over the kernel's outputs ``raw`` = (rec, ints, resid, xhat, bshape,
    npts, x, w, cov), or ``packed`` = (buf, P, bshape, npts, x): the same outputs in one
    array (:func:`_unpack`); ``core_args``: what the covariance call needs.  Its core
    fields are views of the outputs made on first access (:meth:`NativeConicFit._core_fields`)."""
    res = _new(NativeConicFit)
    d = res.__dict__
    d["method"] = method
    d["model"] = model
    d["_n_not_ok"] = n_not_ok
    if hyper:
        d["_hyper"] = True
    if packed is None:
        d["_raw"] = raw
    else:
        d["_packed"] = packed
    d["_core_args"] = core_args
    return res


def _raw_of(d: dict):
    """The kernel's outputs of a native result's ``__dict__`` ``d`` as ``raw`` (see
    :func:`_result`), made from the packed array on first use; None for a result made by
    ``dataclasses.replace`` (fields given)."""
    raw = d.get("_raw")
    if raw is None:
        packed = d.get("_packed")
        if packed is None:
            return None
        buf, p, bshape, npts, x = packed
        r = _REC * p
        resid = buf[r + 3 * p:] if len(buf) > (_REC + 3) * p else None
        raw = (buf[:r].reshape(p, _REC), buf[r:r + 3 * p].view(_I64).reshape(p, 3),
               resid, None, bshape, npts, x, None, None)
        d["_raw"] = raw
    return raw


def _reprojection(x, xh, wf, cf, bshape, npts) -> np.ndarray:
    """``sum_a w_a (x_a - x_hat_a)^T V0[x_a]^-1 (x_a - x_hat_a)`` (pixels^2)."""
    dx = x - xh
    if cf is None:
        q = np.sum(dx * dx, axis=-1)
    else:
        cv = cf.reshape(bshape + (npts, 2, 2))
        det = cv[..., 0, 0] * cv[..., 1, 1] - cv[..., 0, 1] * cv[..., 1, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            q = (cv[..., 1, 1] * dx[..., 0] ** 2 - (cv[..., 0, 1] + cv[..., 1, 0]) * dx[..., 0] * dx[..., 1]
                 + cv[..., 0, 0] * dx[..., 1] ** 2) / det
    w = np.ones(bshape + (npts,)) if wf is None else wf.reshape(bshape + (npts,))
    return np.sum(np.where(w > 0, w * q, 0.0), axis=-1)


# --- the fundamental matrix (native/include/geomfit/fundamental_fit.hpp) ---------------

#: method name -> kernel id (fundamental_fit.hpp, FundMethodId)
_FUND_METHOD_IDS = {
    "ls": 0, "taubin": 1, "hyper_ls": 2, "fns": 3, "heiv": 4, "pgn": 5, "renormalization": 6,
    "hyper_renormalization": 7, "efns": 8, "direct": 9,
}
#: the fundamental-matrix methods that have a native kernel (fit_fundamental, backend="auto")
FUNDAMENTAL_NATIVE_METHODS = tuple(_FUND_METHOD_IDS)
#: options each fundamental kernel understands, and their values (any other: the NumPy path)
_FUND_INIT = {
    "fns": {"taubin": 0, "hyper_ls": 1},
    "heiv": {"taubin": 0, "hyper_ls": 1},
    "pgn": {"taubin": 0, "hyper_ls": 1},
    "efns": {"ls": 0, "taubin": 1, "fns": 2},
    "direct": {"ls": 0, "taubin": 1, "fns": 2, "ls_svd": 3},
}
_FUND_OPTIONS = {
    "fns": ("init", "stabilized", "safeguard"),
    "heiv": ("init", "safeguard"),
    "pgn": ("init", "safeguard"),
    "efns": ("init", "safeguard", "efns_tol", "correct"),
    "direct": ("init",),
}
_RANK_IDS = {None: 0, "svd": 1, "optimal": 2}
#: columns of the fundamental kernel's rec and ints (checked against _core.FUND_COLUMNS)
_FREC, _FINTS = 28, 4


def fundamental_kernel_args(method: str, options: dict, normalize_data):
    """The kernel's option arguments for ``fit_fundamental(..., method, **options)``, or None
    where no kernel covers the call (it then takes the NumPy path, which checks and raises
    what it must)."""
    if method not in _FUND_METHOD_IDS or normalize_data is not None:
        return None
    init, stabilized, safeguard, minit, etol, correct = 0, False, True, -1, -1.0, True
    if options:
        allowed = _FUND_OPTIONS.get(method, ())
        for key, val in options.items():
            if key not in allowed:
                return None
            if key == "init":
                code = _FUND_INIT[method].get(val) if type(val) is str else None
                if code is None:
                    return None
                if method in ("efns", "direct"):
                    minit = code
                else:
                    init = code
            elif key in ("stabilized", "safeguard", "correct"):
                if not isinstance(val, (bool, np.bool_, int)):
                    return None
                if key == "stabilized":
                    stabilized = bool(val)
                elif key == "safeguard":
                    safeguard = bool(val)
                else:
                    correct = bool(val)
            elif key == "efns_tol":
                try:
                    etol = float(val)
                except (TypeError, ValueError):
                    return None
                if not (0.0 <= etol < math.inf):
                    return None
    return (_FUND_METHOD_IDS[method], init, stabilized, safeguard, minit, etol, correct)


def fit_fundamental_native(model, data, method, args, *, weights, cov, tol, max_iter, u0,
                           rank, n_threads, planar_check=True):
    """:func:`geomfit.fit_fundamental` on the native kernel: ``data`` (..., N, 4)
    correspondences (ragged sets already padded), ``args`` from
    :func:`fundamental_kernel_args`, ``rank`` the post-step (None, "svd", "optimal").
    Returns a :class:`~geomfit.FundamentalFit`."""
    x = data if (type(data) is np.ndarray and data.dtype == np.float64) else as_points(data, 4)
    bshape = x.shape[:-2]
    npts = x.shape[-2]
    u0a, bshape = as_start(u0, 9, bshape)
    p = math.prod(bshape)
    if x.shape[:-2] != bshape:
        x = np.broadcast_to(x, bshape + (npts, 4))
    xf = np.ascontiguousarray(x).reshape(p * npts, 4)
    wf = None
    if weights is not None:
        wf = np.ascontiguousarray(np.broadcast_to(as_weights(weights, x.shape[:-1]), bshape + (npts,))).reshape(-1)
    cf = None
    if cov is not None:
        cf = np.ascontiguousarray(np.broadcast_to(as_point_cov(cov, x.shape[:-1], 4), bshape + (npts, 4, 4))).reshape(-1, 4, 4)
    u0f = None if u0a is None else np.ascontiguousarray(np.broadcast_to(u0a, bshape + (9,))).reshape(p, 9)
    mid, init, stabilized, safeguard, minit, etol, correct = args
    return _fundamental_call(model, method, xf, wf, cf, u0f, bshape, npts, mid, tol, max_iter,
                             init, stabilized, safeguard, minit, etol, correct, rank, n_threads,
                             bool(planar_check))


def _fundamental_call(model, method, xf, wf, cf, u0f, bshape, npts, mid, tol, max_iter, init,
                      stabilized, safeguard, minit, etol, correct, rank, n_threads, planar=True):
    c = _core or core()
    if c.FUND_COLUMNS != _FUND_COLUMNS:
        raise ImportError("geomfit._core is another version of the extension (rebuild it)")
    p = math.prod(bshape)
    rec, ints, resid, n_not_ok = c.fit_fundamental(
        xf, _offsets(p, npts), wf, cf, u0f, mid, float(model.f0), tol, max_iter, init,
        stabilized, safeguard, minit, etol, correct, _RANK_IDS[rank], planar, n_threads,
    )
    res = object.__new__(NativeFundamentalFit)
    d = res.__dict__
    if not bshape:
        d.update(u=rec[0, 0:9], status=ints[0, 0, ...], n_iter=ints[0, 1, ...],
                 cost=rec[0, 23, ...], sigma=rec[0, 24, ...], residuals=resid)
    else:
        d.update(u=rec[:, 0:9].reshape(bshape + (9,)), status=ints[:, 0].reshape(bshape),
                 n_iter=ints[:, 1].reshape(bshape), cost=rec[:, 23].reshape(bshape),
                 sigma=rec[:, 24].reshape(bshape), residuals=resid.reshape(bshape + (npts,)))
    d["method"] = method
    d["model"] = model
    d["_n_not_ok"] = n_not_ok
    d["_raw"] = (rec, ints, bshape, npts, xf, wf, cf, rank, planar)
    d["_cov_fn"] = res._native_cov
    return res


#: the extension's FUND_COLUMNS
_FUND_COLUMNS = (_FREC, _FINTS)


def quick_fundamental(x1, x2, method, model, rank, tol, max_iter, errors, n_threads):
    """The fast lane of :func:`geomfit.fit_fundamental` for its commonest call (two float64
    arrays of the same shape, no weights, covariances, start values or options): every
    check the full path makes, in a few comparisons; None where the call needs the full
    path (which then checks everything and raises what it must)."""
    if (x1.dtype is not _F64 or x2.dtype is not _F64 or x1.shape != x2.shape or x1.ndim < 2
            or x1.shape[-1] != 2 or type(method) is not str or method not in _FUND_METHOD_IDS
            or type(errors) is not str or errors not in _QUICK_ERRORS or type(tol) is not float
            or not (0.0 < tol < math.inf) or type(max_iter) is not int or max_iter < 1
            or rank not in _QUICK_RANKS):
        return None
    nthr = _quick_threads(n_threads)
    if nthr < 0:
        return None
    if rank is None:
        rank = None if method in _CONSTRAINED else "svd"
    elif rank == "keep":
        rank = None
    bshape = x1.shape[:-2]
    npts = x1.shape[-2]
    xf = np.concatenate((x1, x2), axis=-1).reshape(-1, 4)
    return _fundamental_call(model, method, xf, None, None, None, bshape, npts,
                             _FUND_METHOD_IDS[method], tol, max_iter, 0, False, True, -1, -1.0,
                             True, rank, nthr)


_QUICK_RANKS = (None, "svd", "optimal", "keep")
_CONSTRAINED = frozenset(("efns", "direct"))


class NativeFundamentalFit(FundamentalFit):
    """A :class:`~geomfit.FundamentalFit` from the native kernel: its fields are views of
    the kernel's packed outputs; the method's extras and the covariance are made on first
    access."""

    def __getattr__(self, name):
        raw = self.__dict__.get("_raw")
        if raw is None or name != "_extra":
            raise AttributeError(name)
        rec, ints, bshape, npts, xf, wf, cf, rank, planar = raw
        flags = ints[:, 2]
        extra = {"n_points": self._n_points()}
        if not (rank is not None and self.method == "ls"):  # (ls + rank step: corrected in pixels)
            extra["u_norm"] = rec[:, 9:18].reshape(bshape + (9,))
        extra["norm"] = rec[:, 18:23].reshape(bshape + (5,))
        if self.method == "efns":
            extra["efns_converged"] = (flags & 8).astype(bool).reshape(bshape)
            extra["recovered"] = (flags & 16).astype(bool).reshape(bshape)
            extra["efns_iter"] = ints[:, 3].reshape(bshape)
        if rank is not None:
            extra["rank"] = rank
        if planar:
            extra["homography_cost"] = rec[:, 26].reshape(bshape)
            extra["planar"] = (flags & 4).astype(bool).reshape(bshape)
        if (flags & 1).any():
            extra["unrepresentable"] = (flags & 1).astype(bool).reshape(bshape)
        if (flags & 64).any():
            extra["zero_disparity"] = (flags & 64).astype(bool).reshape(bshape)
        self.__dict__["_extra"] = extra
        return extra

    def _n_points(self):
        """Correspondences with non-zero weight and finite coordinates (geomfit.schema.n_points)."""
        rec, ints, bshape, npts, xf, wf, cf, rank, _ = self._raw
        fin = np.isfinite(xf).all(axis=-1)
        used = fin if wf is None else fin & (wf > 0)
        return np.sum(used.reshape(bshape + (npts,)), axis=-1)

    def _native_cov(self):
        rec, ints, bshape, npts, xf, wf, cf, rank, _ = self._raw
        p = rec.shape[0]
        user_frame = rank is not None and self.method == "ls"
        return _fundamental_cov(self.model, xf.reshape(p, npts, 4), wf, cf, rec, ints, p, npts,
                                user_frame).reshape(bshape + (9, 9))

    def __getstate__(self):
        _ = self._extra  # (made now: the packed outputs are not kept)
        state = dict(self.__dict__)
        nc = self.normalized_cov
        state.pop("_raw", None)
        state["_cov_fn"] = None
        state["normalized_cov"] = nc
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)


def _fundamental_cov(model, x, wf, cf, rec, ints, p, npts, user_frame) -> np.ndarray:
    """The normalized covariance of a native fundamental fit (as the NumPy path forms it,
    from the kernel's u': the tangent-space inverse (sum W (P xi)(P xi)^T)^-_7 in the frame
    the estimate was made in, mapped to the user's u = N[K u'])."""
    from ._validation import rescale_weights
    from .methods._problem import build_problem, normalized_cov

    out = np.full((p, 9, 9), np.nan)
    good = np.flatnonzero(ints[:, 0] <= 1)
    if good.size == 0:
        return out
    w = np.ones((p, npts)) if wf is None else wf.reshape(p, npts)
    w = np.where(np.isfinite(w), w, 0.0)
    w, _ = rescale_weights(w)
    xg = x[good]
    xg = np.where(np.isfinite(xg), xg, 0.0)
    wg = w[good]
    cg = None
    if cf is not None:
        cg = cf.reshape(p, npts, 4, 4)[good]
        cg = np.where(np.isfinite(cg), cg, np.eye(4))
    wfac = rec[good, 25]
    with np.errstate(all="ignore"):
        if user_frame:
            xn, kmat, scale = xg, np.broadcast_to(np.eye(9), (good.size, 9, 9)), np.ones(good.size)
            un = rec[good, 0:9]
        else:
            xn, kmat, scale = model.similarity_normalize(xg, wg)
            un = rec[good, 9:18]
        prob = build_problem(model, xn, wg, cg)
        cmat = normalized_cov(prob, un, model.dof)
        ku = np.einsum("pij,pj->pi", kmat, un)
        nku = np.linalg.norm(ku, axis=-1)
        uo = ku / nku[:, None]
        jac = (np.eye(9) - uo[:, :, None] * uo[:, None, :]) @ kmat / nku[:, None, None]
        out[good] = jac @ cmat @ np.swapaxes(jac, -1, -2) / (scale**2 * wfac)[:, None, None]
    return out
