"""detect_ellipses_many: many images in worker processes, in input order, identical to
detecting them one after the other; bad n_jobs."""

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
