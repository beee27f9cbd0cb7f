"""The CLI's tables and files: --out (csv/json/parquet), --by, fit ellipse, --plot, detect on
several images (a table with an ``image`` column), --scheduler; the detect name bug."""

from __future__ import annotations

import csv
import json
import logging

import numpy as np
import pytest

import geomfit
from geomfit.cli import main
from geomfit.schema import conic_row

pd = pytest.importorskip("pandas")


def _arc(rng, n, center=(300.0, 200.0), axes=(90.0, 50.0)):
    pts = geomfit.synth.ellipse_points(center, axes, 0.4, n, (0.0, 4.5))
    return pts + 0.4 * rng.standard_normal(pts.shape)


@pytest.fixture
def points_file(tmp_path):
    pts = _arc(np.random.default_rng(1), 40)
    f = tmp_path / "pts.csv"
    f.write_text("x,y\n" + "\n".join(f"{float(x)!r},{float(y)!r}" for x, y in pts) + "\n")
    return f, pts


@pytest.fixture
def table_file(tmp_path):
    rng = np.random.default_rng(2)
    parts = []
    for k, n in enumerate((40, 25, 3, 60)):
        p = _arc(rng, n, center=(100.0 + 120 * k, 200.0))
        parts.append(pd.DataFrame({"contour": f"c{k}", "x": p[:, 0], "y": p[:, 1]}))
    df = pd.concat(parts, ignore_index=True).sample(frac=1.0, random_state=0)
    f = tmp_path / "contours.csv"
    df.to_csv(f, index=False)
    return f, df


def _read_back(path):
    s = path.suffix
    if s == ".json":
        return json.loads(path.read_text())
    if s == ".csv":
        with open(path, newline="") as fh:
            return [{k: v for k, v in r.items()} for r in csv.DictReader(fh)]
    return pd.read_parquet(path).to_dict(orient="records")


@pytest.mark.parametrize("suffix", [".csv", ".json", ".parquet"])
def test_out_round_trips(tmp_path, points_file, suffix, capsys):
    if suffix == ".parquet":
        pytest.importorskip("pyarrow")
    f, pts = points_file
    out = tmp_path / f"fit{suffix}"
    assert main(["fit", "conic", str(f), "--method", "hyper_ls", "--out", str(out)]) == 0
    assert "center" in capsys.readouterr().out  # the report is still printed
    (row,) = _read_back(out)
    ref = conic_row(geomfit.fit_conic(pts, method="hyper_ls"))
    assert row["status"] == "OK" and row["method"] == "hyper_ls"
    assert int(row["n_points"]) == 40 and row["conic_type"] == "ellipse"
    for k in ("u0", "u1", "u2", "u3", "u4", "u5", "cx", "a", "angle_deg_std", "sigma"):
        assert float(row[k]) == pytest.approx(ref[k], rel=1e-12, abs=1e-15), k
    assert list(row) == list(ref)  # the schema's order


def test_fit_ellipse_is_fit_conic_ellipse(tmp_path, capsys):
    x = np.linspace(20, 80, 12)
    f = tmp_path / "hyp.txt"
    np.savetxt(f, np.stack([x, 2000 / x], -1))
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main(["fit", "ellipse", str(f), "--out", str(a)]) == 0
    assert main(["fit", "conic", str(f), "--ellipse", "--out", str(b)]) == 0
    ra, rb = _read_back(a)[0], _read_back(b)[0]
    assert ra == rb
    assert ra["conic_type"] == "ellipse" and ra["ellipse_fallback"] is True
    assert main(["fit", "conic", str(f), "--out", str(b)]) == 0
    assert _read_back(b)[0]["conic_type"] == "hyperbola"
    capsys.readouterr()


def test_by_table_stdout_out_and_json(tmp_path, table_file, capsys):
    f, df = table_file
    assert main(["fit", "conic", str(f), "--by", "contour"]) == 0
    cap = capsys.readouterr()
    assert "4 group(s) by contour: 3 fitted, 1 not (TOO_FEW_POINTS 1)" in cap.err
    rows = list(csv.DictReader(cap.out.splitlines()))
    ref = geomfit.fit_table(df, by="contour")
    assert [r["contour"] for r in rows] == ["c0", "c1", "c2", "c3"]
    assert [r["status"] for r in rows] == ["OK", "OK", "TOO_FEW_POINTS", "OK"]
    np.testing.assert_allclose([float(r["u3"] or "nan") for r in rows], ref["u3"], rtol=1e-15,
                               equal_nan=True)
    assert rows[2]["cx"] == ""  # NaN: an empty field
    out = tmp_path / "fits.json"
    assert main(["fit", "ellipse", str(f), "--by", "contour", "--method", "taubin",
                 "--out", str(out)]) == 0
    recs = json.loads(out.read_text())
    assert len(recs) == 4 and recs[2]["cx"] is None and recs[0]["method"] == "taubin"
    assert "ellipse_fallback" in recs[0]
    assert main(["fit", "conic", str(f), "--by", "contour", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)[3]["n_points"] == 60


def test_by_parquet_multikey_columns_and_fundamental(tmp_path, table_file, capsys):
    pytest.importorskip("pyarrow")
    _, df = table_file
    df = df.rename(columns={"x": "u", "y": "v"}).assign(cam=lambda d: d["contour"] < "c2")
    src = tmp_path / "pts.parquet"
    df.to_parquet(src)
    out = tmp_path / "fits.parquet"
    assert main(["fit", "conic", str(src), "--by", "cam,contour", "--columns", "u,v",
                 "--out", str(out)]) == 0
    got = pd.read_parquet(out)
    assert list(got.columns[:2]) == ["cam", "contour"] and len(got) == 4
    assert got["status"].tolist().count("OK") == 3
    # fundamental: one F per pair
    sc = geomfit.synth.scenes.sphere_scene()
    x1, x2 = sc.noisy(0.5, rng=3)
    pairs = pd.DataFrame({"pair": np.repeat([1, 2], [30, len(x1) - 30]), "x1": x1[:, 0],
                          "y1": x1[:, 1], "x2": x2[:, 0], "y2": x2[:, 1]})
    ff = tmp_path / "pairs.csv"
    pairs.to_csv(ff, index=False)
    fo = tmp_path / "F.csv"
    assert main(["fit", "fundamental", str(ff), "--by", "pair", "--out", str(fo)]) == 0
    rows = _read_back(fo)
    ref = geomfit.fit_fundamental(x1[:30], x2[:30])
    assert rows[0]["status"] == "OK" and rows[0]["rank"] == "2"
    np.testing.assert_allclose([float(rows[0][f"F{i}{j}"]) for i in (1, 2, 3) for j in (1, 2, 3)],
                               np.ravel(ref.F), atol=1e-12)
    capsys.readouterr()


def test_plot_writes_png(tmp_path, points_file, table_file, capsys):
    pytest.importorskip("matplotlib")
    f, _ = points_file
    png = tmp_path / "fit.png"
    assert main(["fit", "conic", str(f), "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    tf, _ = table_file
    png2 = tmp_path / "all.png"
    assert main(["fit", "conic", str(tf), "--by", "contour", "--plot", str(png2),
                 "--out", str(tmp_path / "t.csv")]) == 0
    assert png2.read_bytes()[:4] == b"\x89PNG"
    capsys.readouterr()


def test_usage_errors(tmp_path, points_file, table_file, capsys):
    f, _ = points_file
    tf, _ = table_file
    assert main(["fit", "conic", str(f), "--out", str(tmp_path / "x.xlsx")]) == 2
    assert main(["fit", "conic", str(f), "--scheduler", "local"]) == 2
    assert main(["fit", "conic", str(f), "--plot", str(tmp_path / "x.txt")]) == 2
    assert main(["fit", "conic", str(tf), "--by", "nope"]) == 2
    assert main(["fit", "conic", str(tf), "--by", "contour", "--columns", "x"]) == 2
    assert main(["fit", "conic", str(tf), "--by", "contour", "--robust"]) == 2
    assert main(["fit", "conic", str(tmp_path / "missing.csv"), "--by", "contour"]) == 2
    assert main(["fit", "conic", str(f), "--out", str(tmp_path / "no" / "dir.csv")]) == 2
    err = capsys.readouterr().err
    assert "unknown table format" in err and "--by" in err and "no such column" in err


# --- detect --------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def image_folder(tmp_path_factory):
    pytest.importorskip("skimage")
    from scipy.ndimage import gaussian_filter

    from geomfit.image.draw import write_png
    from geomfit.image.synthetic import Shape, render

    d = tmp_path_factory.mktemp("images")
    for k, (c, ax) in enumerate((((80.0, 60.0), (45.0, 28.0)), ((70.0, 65.0), (35.0, 30.0)))):
        img = render((130, 160), [Shape("ellipse", 0.85, c, ax, 0.3 * k)], background=0.2)
        img = gaussian_filter(img, 0.8)
        write_png(d / f"img{k}.png", np.repeat(img[..., None], 3, axis=-1))
    (d / "notes.txt").write_text("not an image")  # ignored: not an image suffix
    return d


def test_detect_folder_table_with_image_column(tmp_path, image_folder, capsys):
    out = tmp_path / "detections.csv"
    assert main(["detect", str(image_folder), "--out", str(out), "--one-scale"]) == 0
    cap = capsys.readouterr()
    assert "img0.png: 1 ellipse(s)" in cap.out and "img1.png: 1 ellipse(s)" in cap.out
    assert "\r" not in cap.err  # no progress counter: stderr is not a terminal
    rows = _read_back(out)
    assert [r["image"] for r in rows] == ["img0.png", "img1.png"]
    assert abs(float(rows[0]["cx"]) - 80.0) < 1.0 and abs(float(rows[1]["a"]) - 35.0) < 1.0
    assert list(rows[0])[:3] == ["image", "index", "cx"]
    # several files, JSON table; one unreadable file: reported, the others written, exit 2
    bad = tmp_path / "bad.png"
    bad.write_text("not an image")
    js = tmp_path / "d.json"
    rc = main(["detect", str(image_folder / "img1.png"), str(bad), "--out", str(js), "--one-scale"])
    assert rc == 2 and "skipped" in capsys.readouterr().err
    assert [r["image"] for r in json.loads(js.read_text())] == ["img1.png"]
    assert main(["detect", str(image_folder), "--out", str(tmp_path / "o.png")]) == 2


def test_detect_folder_jobs_same_as_one_after_the_other(tmp_path, image_folder, capsys):
    """--jobs 2 (worker processes) and --jobs 1 give the same table, in input order; a bad
    --jobs is a usage error."""
    tables = []
    for jobs in ("1", "2"):
        out = tmp_path / f"j{jobs}.json"
        assert main(["detect", str(image_folder), str(image_folder / "img0.png"), "--jobs", jobs,
                     "--out", str(out), "--one-scale"]) == 0
        lines = [ln for ln in capsys.readouterr().out.splitlines() if "ellipse(s)" in ln]
        assert [ln.split(":")[0].rsplit("/", 1)[-1] for ln in lines] == ["img0.png", "img1.png", "img0.png"]
        tables.append(json.loads(out.read_text()))
    assert tables[0] == tables[1] and [r["image"] for r in tables[0]] == ["img0.png", "img1.png", "img0.png"]
    assert main(["detect", str(image_folder), "--jobs", "-2", "--out", str(tmp_path / "x.json")]) == 2
    assert "--jobs" in capsys.readouterr().err


def test_detect_prints_the_image_name_not_max_axis(image_folder, capsys):
    img = str(image_folder / "img0.png")
    assert main(["detect", img, "--max-axis", "200", "--min-axis", "5", "--one-scale"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"{img}: 1 ellipse(s)") and "max_axis" not in out
    assert main(["detect", img, "--max-axis", "200", "--json", "--one-scale"]) == 0
    assert json.loads(capsys.readouterr().out)["image"] == img


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None, silence_logs=logging.ERROR) as c:
        yield c.scheduler_address


def test_scheduler_table_and_images(tmp_path, table_file, image_folder, cluster, capsys):
    f, df = table_file
    out = tmp_path / "fits.csv"
    assert main(["fit", "conic", str(f), "--by", "contour", "--scheduler", cluster,
                 "--out", str(out)]) == 0
    rows = _read_back(out)
    ref = geomfit.fit_table(df, by="contour")
    assert [r["contour"] for r in rows] == ref["contour"].tolist()
    np.testing.assert_allclose([float(r["u0"] or "nan") for r in rows], ref["u0"], rtol=1e-12,
                               equal_nan=True)
    det = tmp_path / "det.csv"
    assert main(["detect", str(image_folder), "--scheduler", cluster, "--out", str(det),
                 "--one-scale"]) == 0
    assert [r["image"] for r in _read_back(det)] == ["img0.png", "img1.png"]
    capsys.readouterr()
