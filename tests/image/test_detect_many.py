"""detect_ellipses_many: many images in worker processes, in input order, identical to
detecting them one after the other; bad n_jobs.  The fine pass's front in a second
thread (``overlap_pixels``): the same detections as in one thread, its errors raised."""

from __future__ import annotations

import numpy as np
import pytest

from geomfit.errors import InvalidParameterError
from geomfit.image import DetectorParams, detect_ellipses, detect_ellipses_many
from geomfit.image.many import resolve_jobs
from geomfit.image.synthetic import random_scene


def _key(found):
    return [(e.center.tolist(), e.semi_axes.tolist(), float(e.angle), e.points.tolist(), e.std.tolist())
            for e in found]


def test_many_is_serial_detection_in_order():
    imgs = [random_scene(s).image for s in (4, 0, 9, 2, 5)]
    ref = [detect_ellipses(im, min_support=0.25) for im in imgs]
    for jobs in (1, 2, 3):
        got = detect_ellipses_many(imgs, n_jobs=jobs, min_support=0.25)
        assert len(got) == len(imgs)
        assert [_key(f) for f in got] == [_key(f) for f in ref]
    assert sum(len(f) for f in ref) >= 8  # (the scenes have ellipses to find)


def test_many_with_params_details_and_a_generator():
    imgs = [random_scene(s).image for s in range(3)]
    p = DetectorParams(fine=False)
    got = detect_ellipses_many((im for im in imgs), p, n_jobs=2, details=True)
    for im, det in zip(imgs, got):
        assert hasattr(det, "edges") and _key(det) == _key(detect_ellipses(im, p))
    assert detect_ellipses_many([], n_jobs=2) == []


def test_many_errors():
    with pytest.raises(InvalidParameterError, match="n_jobs"):
        detect_ellipses_many([np.zeros((20, 20))], n_jobs=-1)
    with pytest.raises(InvalidParameterError, match="n_jobs"):
        detect_ellipses_many([np.zeros((20, 20))], n_jobs=1.5)
    with pytest.raises(InvalidParameterError):
        detect_ellipses_many([np.zeros((20, 20))], n_jobs=2, no_such_setting=1)
    with pytest.raises(InvalidParameterError, match="params"):
        detect_ellipses_many([np.zeros((20, 20))], params={"sigma": 2})
    # a bad image raises the error detect_ellipses raises for it, from a worker too
    with pytest.raises(Exception) as serial:
        detect_ellipses(np.zeros((3, 4, 5, 6)))
    with pytest.raises(type(serial.value)):
        detect_ellipses_many([np.zeros((20, 20)), np.zeros((3, 4, 5, 6))], n_jobs=2)


def test_resolve_jobs():
    assert resolve_jobs(None, 1000) >= 1
    assert resolve_jobs(0, 1000) == resolve_jobs(None, 1000)
    assert resolve_jobs(8, 3) == 3 and resolve_jobs(2, 0) == 1


def test_overlapped_fine_front_is_the_one_thread_result(monkeypatch):
    from geomfit.image.detect import pipeline

    monkeypatch.setattr(pipeline, "_cores", lambda: 2)  # (a one-core machine would not overlap)
    started = []
    real = pipeline._Background.__init__

    def counting(self, fn, *args):
        started.append(fn)
        real(self, fn, *args)

    monkeypatch.setattr(pipeline._Background, "__init__", counting)
    imgs = [random_scene(s).image for s in (0, 3, 7)]
    for im in imgs:
        one = detect_ellipses(im, overlap_pixels=0)
        assert not started
        both = detect_ellipses(im)
        assert started == [pipeline.scale_edges]
        assert _key(both) == _key(one)
        det = detect_ellipses(im, details=True)
        assert _key(det) == _key(one) and det.edges is not None
        started.clear()
    # not for images above overlap_pixels, nor without the fine pass, nor where the
    # image is noise-limited (no fine pass)
    detect_ellipses(imgs[0], overlap_pixels=imgs[0].size - 1)
    detect_ellipses(imgs[0], fine=False)
    noisy = np.clip(imgs[0] + np.random.default_rng(0).normal(0, 0.1, imgs[0].shape), 0, 1)
    assert detect_ellipses(noisy, details=True).edges.grad_noise > 0
    assert not started


def test_overlapped_fine_front_raises_its_error(monkeypatch):
    from geomfit.image.detect import pipeline

    monkeypatch.setattr(pipeline, "_cores", lambda: 2)
    real = pipeline.scale_edges

    def failing(gray, p, sigma, *args, **kw):
        if sigma != p.sigma:
            raise MemoryError("the fine scale")
        return real(gray, p, sigma, *args, **kw)

    monkeypatch.setattr(pipeline, "scale_edges", failing)
    with pytest.raises(MemoryError, match="the fine scale"):
        detect_ellipses(random_scene(0).image)


def test_workers_detect_in_one_thread(monkeypatch):
    from geomfit.image.detect import pipeline

    monkeypatch.setattr(pipeline, "_ONE_THREAD", False)
    monkeypatch.setattr(pipeline, "_cores", lambda: 2)
    pipeline.one_thread()
    assert pipeline._ONE_THREAD
    monkeypatch.setattr(pipeline, "_Background", None)  # (would raise if used)
    assert _key(detect_ellipses(random_scene(1).image)) == _key(
        detect_ellipses(random_scene(1).image, overlap_pixels=0))
