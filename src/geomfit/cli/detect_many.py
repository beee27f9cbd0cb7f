"""``geomfit detect`` on several images or folders: one table of the detections.

One image without a table (``--out`` absent or an overlay ``.png``) is the report of
:func:`geomfit.cli.image_cmds._detect_and_report`.  Otherwise the images are detected in
``--jobs`` worker processes (default: every core; 1: in turn in this process; or, with
``--scheduler``, one Dask task per image), reported in input order, and:

* stdout: one line per image (``--json``: a list of one document per image);
* ``--out FILE.csv|.json|.parquet``: one row per ellipse, column ``image`` the file's
  name, then ``index`` (in the image), the labelled ellipse fields and error bars of
  :func:`geomfit.schema.ellipse_fields`, ``support, residual, stroke, polarity,
  n_points`` and ``u0 .. u5``;
* stderr: a ``[k/n]`` counter when stderr is a terminal; a line for each image that could
  not be read (the others go on; exit status 2 at the end).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from ._io import CliError
from ._output import IMAGE_SUFFIXES, table_suffix, write_rows

__all__ = ["run", "image_paths", "detect_file", "detection_rows", "DETECTION_KEYS"]

#: the columns of the detection table, in order
DETECTION_KEYS = ("image", "index", "cx", "cy", "a", "b", "angle_deg", "cx_std", "cy_std",
                  "a_std", "b_std", "angle_deg_std", "support", "residual", "stroke",
                  "polarity", "n_points", "u0", "u1", "u2", "u3", "u4", "u5")


def image_paths(items: list[str]) -> list[str]:
    """Files as given, folders replaced by their image files (sorted by name; not recursive)."""
    out: list[str] = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            found = sorted(str(q) for q in p.iterdir()
                           if q.is_file() and q.suffix.lower() in IMAGE_SUFFIXES)
            if not found:
                raise CliError(f"{item}: no image files ({', '.join(IMAGE_SUFFIXES)}) in the folder")
            out.extend(found)
        elif not p.exists():
            raise CliError(f"{item}: no such file")
        else:
            out.append(str(p))
    return out


def detect_file(path: str, kw: dict) -> dict:
    """Detect the ellipses of one image file: a picklable document (for a Dask worker)
    ``{"path", "image", "shape", "time_s", "ellipses": [row, ...], "error"}``."""
    from .. import image as gi

    doc = {"path": path, "image": Path(path).name, "shape": None, "time_s": 0.0,
           "ellipses": [], "error": None}
    try:
        img = gi.load_image(path)
        t0 = time.perf_counter()
        found = gi.detect_ellipses(img, **kw)
        doc["time_s"] = time.perf_counter() - t0
    except (gi.ImageError, gi.MissingExtraError) as exc:
        doc["error"] = str(exc)
        return doc
    doc["shape"] = list(getattr(img, "shape", ()))
    doc["ellipses"] = detection_rows(found, doc["image"])
    return doc


def detection_rows(found, image: str) -> list[dict]:
    """One flat dict per :class:`~geomfit.image.DetectedEllipse` (:data:`DETECTION_KEYS`)."""
    import numpy as np

    from ..schema import ellipse_fields

    rows = []
    for k, e in enumerate(found):
        f = ellipse_fields(e.center, e.semi_axes, e.angle, e.std)
        row = {"image": image, "index": k}
        row.update({key: float(v) for key, v in f.items()})
        row.update(support=float(e.support), residual=float(e.residual), stroke=float(e.stroke),
                   polarity=int(e.polarity), n_points=int(e.points.shape[0]))
        u = np.asarray(e.u, dtype=float)
        row.update({f"u{j}": float(u[j]) for j in range(6)})
        rows.append(row)
    return rows


class _Progress:
    """``[k/n] name`` on stderr, rewritten in place (only when stderr is a terminal)."""

    def __init__(self, n: int):
        self.n, self.k = n, 0
        self.on = n > 1 and hasattr(sys.stderr, "isatty") and sys.stderr.isatty()

    def clear(self) -> None:
        if self.on:
            sys.stderr.write("\r\x1b[K")
            sys.stderr.flush()

    def step(self, name: str) -> None:
        self.k += 1
        if self.on:
            sys.stderr.write(f"\r\x1b[K[{self.k}/{self.n}] {name}")
            sys.stderr.flush()


def run(args) -> int:
    from .image_cmds import _detect_and_report, _read, detect_kwargs

    paths = image_paths(list(args.image))
    out = getattr(args, "out", None)
    overlay = bool(out) and Path(out).suffix.lower() in IMAGE_SUFFIXES
    table = bool(out) and not overlay
    if table:
        table_suffix(out)
    scheduler = getattr(args, "scheduler", None)
    if len(paths) == 1 and not table and not scheduler:
        return _detect_and_report(_read(paths[0]), paths[0], args)
    if overlay:
        raise CliError(f"--out {out}: an overlay draws one image; for several images write a "
                       "table (.csv, .json, .parquet)")
    kw = detect_kwargs(args)
    t0 = time.perf_counter()
    docs = _on_cluster(paths, kw, scheduler, args) if scheduler else _here(paths, kw, args)
    if table:
        rows = [r for d in docs for r in d["ellipses"]]
        write_rows(out, rows, list(DETECTION_KEYS))
    if getattr(args, "json", False):
        from .fit_conic import json_safe

        print(json.dumps(json_safe([{k: d[k] for k in ("path", "image", "shape", "time_s",
                                                       "ellipses", "error")} for d in docs]),
                         indent=1))
    bad = [d for d in docs if d["error"]]
    n_ell = sum(len(d["ellipses"]) for d in docs)
    where = f", table written to {out}" if table else ""
    print(f"geomfit: {n_ell} ellipse(s) in {len(docs) - len(bad)} image(s) in "
          f"{time.perf_counter() - t0:.2f} s{where}"
          + (f"; {len(bad)} image(s) could not be read" if bad else ""), file=sys.stderr)
    return 2 if bad else 0


def _report(doc: dict, progress: _Progress, args) -> None:
    progress.clear()
    if doc["error"]:
        print(f"geomfit: skipped {doc['path']}: {doc['error']}", file=sys.stderr)
    elif not getattr(args, "json", False):
        print(f"{doc['path']}: {len(doc['ellipses'])} ellipse(s) in {doc['time_s']:.2f} s")
        sys.stdout.flush()
    progress.step(doc["image"])


def _here(paths: list[str], kw: dict, args) -> list[dict]:
    from ..errors import InvalidParameterError
    from ..image.many import parallel_map, resolve_jobs

    jobs = getattr(args, "jobs", None)
    try:
        resolve_jobs(jobs, len(paths))
    except InvalidParameterError as exc:
        raise CliError(f"--jobs: {exc}") from None
    progress = _Progress(len(paths))
    docs = []
    try:
        for doc in parallel_map(detect_file, paths, jobs, kw=kw):
            docs.append(doc)
            _report(doc, progress, args)
    finally:
        progress.clear()
    return docs


def _on_cluster(paths: list[str], kw: dict, address: str, args) -> list[dict]:
    try:
        from .. import dask as gdask

        client = gdask.client(address)
        import distributed
    except ImportError as exc:
        raise CliError(str(exc)) from None
    except Exception as exc:  # noqa: BLE001 - an unreachable scheduler, a bad address
        raise CliError(f"--scheduler {address}: {exc}") from None
    progress = _Progress(len(paths))
    try:
        futures = client.map(detect_file, paths, kw=kw, pure=False)
        for fut in distributed.as_completed(futures):
            _report(fut.result(), progress, args)
        docs = [f.result() for f in futures]
    finally:
        progress.clear()
        client.close()
    return docs
