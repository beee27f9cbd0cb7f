// geomfit._core's kernels of the ellipse detector (geomfit.image): arrays in, arrays out.
// The Python side (src/geomfit/image/_native_image.py) checks dtypes and contiguity and
// keeps the NumPy code each kernel replaces as the reference; this layer checks the
// shapes, releases the GIL and copies the results into NumPy arrays.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>

#include <algorithm>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <vector>

#include "geomfit/image/arcs.hpp"
#include "geomfit/image/bridge.hpp"
#include "geomfit/image/chains.hpp"
#include "geomfit/image/conic_geometry.hpp"
#include "geomfit/image/conics.hpp"
#include "geomfit/image/edges.hpp"
#include "geomfit/image/filters.hpp"
#include "geomfit/image/fits.hpp"
#include "geomfit/image/interference.hpp"
#include "geomfit/image/neighbours.hpp"
#include "geomfit/image/pairs.hpp"

namespace nb = nanobind;

namespace {

using Img = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using I2 = nb::ndarray<const std::int64_t, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using D2 = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using D1 = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using I1 = nb::ndarray<const std::int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

template <class T> nb::ndarray<nb::numpy, T> to_numpy(const std::vector<T>& v) {
  T* data = new T[v.empty() ? 1 : v.size()];
  std::copy(v.begin(), v.end(), data);
  nb::capsule owner(data, [](void* p) noexcept { delete[] static_cast<T*>(p); });
  return nb::ndarray<nb::numpy, T>(data, {v.size()}, owner);
}

// edge_nms: (mag, gx, gy) (H, W), thresholds, border >= 1 -> r, c, m0, nx, ny, mp, mm of
// the edge pixels that survive non-maximum suppression and hysteresis, in raster order
nb::tuple edge_nms(Img mag, Img gx, Img gy, double low, double high, std::int64_t border) {
  const std::size_t h = mag.shape(0), w = mag.shape(1);
  if (gx.shape(0) != h || gx.shape(1) != w || gy.shape(0) != h || gy.shape(1) != w)
    throw std::invalid_argument("mag, gx and gy must have the same shape");
  if (border < 1) throw std::invalid_argument("border must be >= 1");
  geomfit::image::EdgePixels e;
  {
    nb::gil_scoped_release release;
    e = geomfit::image::nms_hysteresis(mag.data(), gx.data(), gy.data(), static_cast<std::int64_t>(h),
                                       static_cast<std::int64_t>(w), low, high, border);
  }
  return nb::make_tuple(to_numpy(e.r), to_numpy(e.c), to_numpy(e.m0), to_numpy(e.nx), to_numpy(e.ny),
                        to_numpy(e.mp), to_numpy(e.mm));
}

// edge_chains: rc (M, 2) int64, normal (M, 2), image shape, cos of the link angle, the
// shortest chain -> (nodes, offsets)
nb::tuple edge_chains(I2 rc, D2 normal, std::int64_t h, std::int64_t w, double cosmax,
                      std::int64_t min_length) {
  const std::size_t m = rc.shape(0);
  if (rc.shape(1) != 2 || normal.shape(0) != m || normal.shape(1) != 2)
    throw std::invalid_argument("rc and normal must be (M, 2)");
  if (h < 0 || w < 0 || (h + 2) * (w + 2) > (std::int64_t{1} << 40))
    throw std::invalid_argument("bad image shape");
  geomfit::image::ChainList c;
  {
    nb::gil_scoped_release release;
    c = geomfit::image::edge_chains(rc.data(), normal.data(), static_cast<std::int64_t>(m), h, w, cosmax,
                                    min_length);
  }
  return nb::make_tuple(to_numpy(c.nodes), to_numpy(c.offsets));
}

// a (k, p) view of a 1-D array (any element stride) by strides (sr, sc) over its
// entries, checked to stay inside it
using S1 = nb::ndarray<const double, nb::ndim<1>, nb::device::cpu>;
using S2 = nb::ndarray<const double, nb::ndim<2>, nb::device::cpu>;
geomfit::image::Strided view(const S1& a, std::int64_t sr, std::int64_t sc, std::int64_t k, std::int64_t p) {
  if (sr < 0 || sc < 0) throw std::invalid_argument("strides must be >= 0");
  const std::int64_t last = (k - 1) * sr + (p - 1) * sc;
  if (k > 0 && p > 0 && last >= static_cast<std::int64_t>(a.shape(0)))
    throw std::invalid_argument("a point array is too short for its shape and strides");
  const std::int64_t es = a.stride(0);
  return {a.data(), sr * es, sc * es};
}

// on_conic: u (6, P) (any strides), the points' x, y and normals as 1-D arrays (any
// stride) read as (K, P) by one (sr, sc) pair, tol (P,) -> bool (K, P)
nb::ndarray<nb::numpy, bool> on_conic(S2 u, S1 px, S1 py, S1 nx, S1 ny, std::int64_t k, std::int64_t sr,
                                      std::int64_t sc, D1 tol, double cosmin, double f0) {
  const std::size_t p = u.shape(1);
  if (u.shape(0) != 6 || tol.shape(0) != p) throw std::invalid_argument("u must be (6, P) and tol (P,)");
  if (k < 0) throw std::invalid_argument("k must be >= 0");
  const std::int64_t pp = static_cast<std::int64_t>(p);
  const auto vx = view(px, sr, sc, k, pp), vy = view(py, sr, sc, k, pp);
  const auto wx = view(nx, sr, sc, k, pp), wy = view(ny, sr, sc, k, pp);
  const std::size_t n = static_cast<std::size_t>(k) * p;
  bool* out = new bool[n > 0 ? n : 1];
  nb::capsule owner(out, [](void* q) noexcept { delete[] static_cast<bool*>(q); });
  {
    nb::gil_scoped_release release;
    geomfit::image::on_conic(u.data(), u.stride(0), u.stride(1), k, pp, vx, vy, wx, wy, tol.data(), cosmin, f0,
                             out);
  }
  return nb::ndarray<nb::numpy, bool>(out, {static_cast<std::size_t>(k), p}, owner);
}

// on_conic_at: u (G, 6) conics, tol (G,), (conic, point) index pairs which, idx (K,),
// the points xy and their normals (M, 2) -> bool (K,): on_conic of each pair
nb::ndarray<nb::numpy, bool> on_conic_at(D2 u, D1 tol, I1 which, I1 idx, D2 xy, D2 normal, double cosmin,
                                         double f0) {
  const std::size_t g = u.shape(0), k = which.shape(0), m = xy.shape(0);
  if (u.shape(1) != 6 || tol.shape(0) != g) throw std::invalid_argument("u must be (G, 6) and tol (G,)");
  if (xy.shape(1) != 2 || normal.shape(0) != m || normal.shape(1) != 2)
    throw std::invalid_argument("xy and normal must be (M, 2)");
  if (idx.shape(0) != k) throw std::invalid_argument("which and idx must have the same length");
  const std::int64_t* pw = which.data();
  const std::int64_t* pi = idx.data();
  const std::int64_t ng = static_cast<std::int64_t>(g), nm = static_cast<std::int64_t>(m);
  for (std::size_t q = 0; q < k; ++q)
    if (pw[q] < 0 || pw[q] >= ng || pi[q] < 0 || pi[q] >= nm) throw std::invalid_argument("index out of range");
  bool* out = new bool[k > 0 ? k : 1];
  nb::capsule owner(out, [](void* q) noexcept { delete[] static_cast<bool*>(q); });
  {
    nb::gil_scoped_release release;
    geomfit::image::on_conic_at(u.data(), tol.data(), pw, pi, static_cast<std::int64_t>(k), xy.data(), normal.data(),
                                cosmin, f0, out);
  }
  return nb::ndarray<nb::numpy, bool>(out, {k}, owner);
}

// interfered: the conic u (6,), the ellipse's points pts (K, 2), the edge points xy (M, 2),
// the radius and foreign_dist -> bool (K,), or None for non-finite points or radius (the
// caller runs the NumPy code)
nb::object interfered(D1 u, D2 pts, D2 xy, double r, double foreign_dist, double f0) {
  if (u.shape(0) != 6 || pts.shape(1) != 2 || xy.shape(1) != 2)
    throw std::invalid_argument("u must be (6,), pts and xy (N, 2)");
  const std::size_t k = pts.shape(0);
  const double* q = pts.data();
  if (std::isinf(r)) return nb::none();
  for (std::size_t i = 0; i < 2 * k; ++i)
    if (!std::isfinite(q[i])) return nb::none();
  bool* out = new bool[k > 0 ? k : 1];
  nb::capsule owner(out, [](void* v) noexcept { delete[] static_cast<bool*>(v); });
  {
    nb::gil_scoped_release release;
    geomfit::image::interfered(u.data(), q, static_cast<std::int64_t>(k), xy.data(),
                               static_cast<std::int64_t>(xy.shape(0)), r, foreign_dist, f0, out);
  }
  return nb::cast(nb::ndarray<nb::numpy, bool>(out, {k}, owner));
}

// convex_pairs: x (S, K, 2) arc samples, nin (S, K - 2, 2) inner normals, pair indices
// ii, jj (P,) into the S arcs -> bool (P,): each arc on the inner side of the other's
// tangents (geomfit.image.detect.hypotheses.convex_pairs)
using D3 = nb::ndarray<const double, nb::ndim<3>, nb::c_contig, nb::device::cpu>;
nb::ndarray<nb::numpy, bool> convex_pairs(D3 x, D3 nin, I1 ii, I1 jj, double tol) {
  const std::size_t s = x.shape(0), k = x.shape(1), p = ii.shape(0);
  if (x.shape(2) != 2 || k < 2 || nin.shape(0) != s || nin.shape(1) != k - 2 || nin.shape(2) != 2)
    throw std::invalid_argument("x must be (S, K, 2) with K >= 2 and nin (S, K - 2, 2)");
  if (jj.shape(0) != p) throw std::invalid_argument("ii and jj must have the same length");
  const std::int64_t* pi = ii.data();
  const std::int64_t* pj = jj.data();
  const std::int64_t ns = static_cast<std::int64_t>(s);
  for (std::size_t q = 0; q < p; ++q)
    if (pi[q] < 0 || pi[q] >= ns || pj[q] < 0 || pj[q] >= ns) throw std::invalid_argument("pair index out of range");
  bool* out = new bool[p > 0 ? p : 1];
  nb::capsule owner(out, [](void* q) noexcept { delete[] static_cast<bool*>(q); });
  {
    nb::gil_scoped_release release;
    geomfit::image::convex_pairs(x.data(), nin.data(), static_cast<std::int64_t>(k), pi, pj,
                                 static_cast<std::int64_t>(p), tol, out);
  }
  return nb::ndarray<nb::numpy, bool>(out, {p}, owner);
}

// bridge: an ellipse (centre, semi-axes, angle) with nb bins, the pair's arcs pa, pb and
// the points pts (N, 2), the image shape (h, w; h < 0: none), the smoothed image (or
// None), its sigma, the eight settings (margin, inside, occluded_bridge, occluded_dist,
// occluded_gap_dist, occluded_edge, occluded_diff, occluded_support) and need (NaN: none)
// -> the covered fraction (geomfit.image.detect.evidence.bridge)
double bridge(double cx, double cy, double a, double b, double angle, std::int64_t nbins, D2 pa, D2 pb, D2 pts,
              std::int64_t h, std::int64_t w, std::optional<Img> smooth, double sigma, D1 settings, double need) {
  if (pa.shape(1) != 2 || pb.shape(1) != 2 || pts.shape(1) != 2) throw std::invalid_argument("points must be (N, 2)");
  if (nbins < 1 || nbins > (std::int64_t{1} << 26)) throw std::invalid_argument("nbins must be in [1, 2**26]");
  if (settings.shape(0) != 8) throw std::invalid_argument("settings must have 8 values");
  const double* img = nullptr;
  std::int64_t ih = h, iw = w;
  if (smooth) {
    ih = static_cast<std::int64_t>(smooth->shape(0));
    iw = static_cast<std::int64_t>(smooth->shape(1));
    if (ih < 1 || iw < 1) throw std::invalid_argument("the smoothed image is empty");
    img = smooth->data();
  }
  const double* s = settings.data();
  const geomfit::image::BridgeParams p{s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7]};
  nb::gil_scoped_release release;
  return geomfit::image::bridge(cx, cy, a, b, angle, nbins, pa.data(), static_cast<std::int64_t>(pa.shape(0)),
                                pb.data(), static_cast<std::int64_t>(pb.shape(0)), pts.data(),
                                static_cast<std::int64_t>(pts.shape(0)), h >= 0, h, w, img, ih, iw, sigma, p, need);
}

// correlate1d: a (H, W), odd-length symmetric (sym 1) or antisymmetric (sym -1) weights,
// axis 0 or 1 -> (H, W), the border replicated
nb::ndarray<nb::numpy, double> correlate1d(Img a, D1 weights, int sym, int axis) {
  const std::size_t h = a.shape(0), w = a.shape(1), n = weights.shape(0);
  if (n % 2 != 1) throw std::invalid_argument("odd-length weights only");
  if (sym != 1 && sym != -1) throw std::invalid_argument("sym must be 1 or -1");
  if (axis != 0 && axis != 1) throw std::invalid_argument("axis must be 0 or 1");
  const std::int64_t s = static_cast<std::int64_t>(n / 2);
  const double* wt = weights.data();
  for (std::int64_t k = 0; k < s; ++k)  // (the symmetry the summation order relies on)
    if (wt[k] != sym * wt[2 * s - k]) throw std::invalid_argument("weights are not (anti)symmetric");
  double* out = new double[h * w > 0 ? h * w : 1];
  nb::capsule owner(out, [](void* q) noexcept { delete[] static_cast<double*>(q); });
  {
    nb::gil_scoped_release release;
    geomfit::image::correlate1d_nearest(a.data(), static_cast<std::int64_t>(h), static_cast<std::int64_t>(w),
                                        wt, s, sym, axis, out);
  }
  return nb::ndarray<nb::numpy, double>(out, {h, w}, owner);
}

// split_arcs: the chains' phi and s one after the other, offsets (C + 1), the reversal
// limit of each chain (C,) -> the pieces (chain, start, stop), by chain, sorted within
nb::tuple split_arcs(D1 phi, D1 s, I1 offsets, D1 rev, double inv_radius, std::int64_t window,
                     std::int64_t min_points) {
  const std::size_t t = phi.shape(0), nc = rev.shape(0);
  if (s.shape(0) != t || offsets.shape(0) != nc + 1) throw std::invalid_argument("phi, s, offsets, rev: bad shapes");
  const std::int64_t* off = offsets.data();
  if (off[0] != 0 || off[nc] != static_cast<std::int64_t>(t)) throw std::invalid_argument("bad offsets");
  for (std::size_t c = 0; c < nc; ++c)
    if (off[c + 1] < off[c]) throw std::invalid_argument("bad offsets");
  if (window < 1) throw std::invalid_argument("window must be >= 1");
  std::vector<std::int64_t> chain, start, stop;
  {
    nb::gil_scoped_release release;
    for (std::size_t c = 0; c < nc; ++c) {
      const auto pieces = geomfit::image::split_one(phi.data() + off[c], s.data() + off[c], off[c + 1] - off[c],
                                                    inv_radius, rev.data()[c], window, min_points);
      for (const auto& [a, b] : pieces) {
        chain.push_back(static_cast<std::int64_t>(c));
        start.push_back(a);
        stop.push_back(b);
      }
    }
  }
  return nb::make_tuple(to_numpy(chain), to_numpy(start), to_numpy(stop));
}

// padded: the groups' indices one after the other (flat), their sizes (G,), xy (N, 2),
// max_points (< 0: all), lmax (>= the longest strided group) -> pts (G, lmax, 2), w (G, lmax)
nb::tuple padded(I1 flat, I1 sizes, D2 xy, std::int64_t max_points, std::int64_t lmax) {
  const std::size_t g = sizes.shape(0), nxy = xy.shape(0);
  if (xy.shape(1) != 2) throw std::invalid_argument("xy must be (N, 2)");
  const std::int64_t* sz = sizes.data();
  std::int64_t total = 0;
  for (std::size_t k = 0; k < g; ++k) {
    if (sz[k] < 0) throw std::invalid_argument("negative group size");
    const std::int64_t m = max_points < 0 ? sz[k] : std::min(sz[k], max_points);
    if (m > lmax) throw std::invalid_argument("lmax is shorter than a group");
    total += sz[k];
  }
  if (total != static_cast<std::int64_t>(flat.shape(0))) throw std::invalid_argument("sizes do not add up to flat");
  const std::int64_t* f = flat.data();
  for (std::int64_t i = 0; i < total; ++i)
    if (f[i] < 0 || f[i] >= static_cast<std::int64_t>(nxy)) throw std::invalid_argument("index out of range");
  const std::size_t L = static_cast<std::size_t>(lmax < 0 ? 0 : lmax);
  double* pts = new double[2 * g * L > 0 ? 2 * g * L : 1]();
  nb::capsule own_p(pts, [](void* q) noexcept { delete[] static_cast<double*>(q); });
  double* w = new double[g * L > 0 ? g * L : 1]();
  nb::capsule own_w(w, [](void* q) noexcept { delete[] static_cast<double*>(q); });
  {
    nb::gil_scoped_release release;
    geomfit::image::padded(f, sz, static_cast<std::int64_t>(g), xy.data(), max_points,
                           static_cast<std::int64_t>(L), pts, w);
  }
  return nb::make_tuple(nb::ndarray<nb::numpy, double>(pts, {g, L, 2}, own_p),
                        nb::ndarray<nb::numpy, double>(w, {g, L}, own_w));
}

// pairs_within: xy (N, 2), queries (Q, 2) or None (the pairs q < p of xy), r -> (q, p)
nb::tuple pairs_within(D2 xy, std::optional<D2> queries, double r) {
  if (xy.shape(1) != 2 || (queries && queries->shape(1) != 2)) throw std::invalid_argument("points must be (N, 2)");
  const bool self = !queries.has_value();
  const double* q = self ? xy.data() : queries->data();
  const std::int64_t nq = static_cast<std::int64_t>(self ? xy.shape(0) : queries->shape(0));
  geomfit::image::Pairs pr;
  {
    nb::gil_scoped_release release;
    pr = geomfit::image::pairs_within(xy.data(), static_cast<std::int64_t>(xy.shape(0)), q, nq, r, self);
  }
  return nb::make_tuple(to_numpy(pr.q), to_numpy(pr.p));
}

// conic_geometry: u (G, 6), f0 -> kind (G,), center (G, 2), semi (G, 2), y2, x2 (G,), or
// None when a norm overflows
nb::object conic_geometry(D2 u, double f0) {
  if (u.shape(1) != 6) throw std::invalid_argument("u must be (G, 6)");
  const std::size_t g = u.shape(0);
  std::vector<std::int64_t> kind(g);
  std::vector<double> center(2 * g), semi(2 * g), y2(g), x2(g);
  bool ok;
  {
    nb::gil_scoped_release release;
    ok = geomfit::image::conic_geometry(u.data(), static_cast<std::int64_t>(g), f0, kind.data(), center.data(),
                                        semi.data(), y2.data(), x2.data());
  }
  if (!ok) return nb::none();
  return nb::make_tuple(to_numpy(kind), to_numpy(center), to_numpy(semi), to_numpy(y2), to_numpy(x2));
}

// agreement_near: per conic (S,): cx, cy, half, ell, ca, sa, ea, ec, bs, r_lo, r_hi and
// ut (6, S); per arc: lo, hi, m (A, 2), rho (A,) and the samples sxx, sxy, snx, sny
// (K, A) -> (S, A) fractions of each arc's samples on each conic
using B1 = nb::ndarray<const bool, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
nb::ndarray<nb::numpy, double> agreement_near(D1 cx, D1 cy, D1 half, B1 ell, D1 ca, D1 sa, D1 ea, D1 ec, D1 bs,
                                              D1 r_lo, D1 r_hi, D2 ut, D2 lo, D2 hi, D2 m, D1 rho, D2 sxx, D2 sxy,
                                              D2 snx, D2 sny, double tol, double cosmin, double f0) {
  const std::size_t ns = cx.shape(0), na = rho.shape(0), k = sxx.shape(0);
  for (const D1* a : {&cy, &half, &ca, &sa, &ea, &ec, &bs, &r_lo, &r_hi})
    if (a->shape(0) != ns) throw std::invalid_argument("the conics' arrays must be (S,)");
  if (ell.shape(0) != ns || ut.shape(0) != 6 || ut.shape(1) != ns) throw std::invalid_argument("ell (S,), ut (6, S)");
  for (const D2* a : {&lo, &hi, &m})
    if (a->shape(0) != na || a->shape(1) != 2) throw std::invalid_argument("the arcs' boxes must be (A, 2)");
  for (const D2* a : {&sxx, &sxy, &snx, &sny})
    if (a->shape(0) != k || a->shape(1) != na) throw std::invalid_argument("the samples must be (K, A)");
  geomfit::image::ConicSide C{cx.data(), cy.data(), half.data(), ca.data(), sa.data(), ea.data(), ec.data(),
                              bs.data(), r_lo.data(), r_hi.data(), ell.data(), ut.data()};
  geomfit::image::ArcSide A{lo.data(), hi.data(), m.data(), rho.data(), sxx.data(), sxy.data(), snx.data(), sny.data()};
  double* out = new double[ns * na > 0 ? ns * na : 1]();
  nb::capsule owner(out, [](void* q) noexcept { delete[] static_cast<double*>(q); });
  {
    nb::gil_scoped_release release;
    geomfit::image::agreement_near(C, static_cast<std::int64_t>(ns), A, static_cast<std::int64_t>(na),
                                   static_cast<std::int64_t>(k), tol, cosmin, f0, out);
  }
  return nb::ndarray<nb::numpy, double>(out, {ns, na}, owner);
}

// diff_medians: gray (H, W) -> (median of the finite neighbour differences, median of
// their absolute deviations), or None when none is finite
nb::object diff_medians(Img g) {
  double med = 0.0, mad = 0.0;
  bool ok;
  {
    nb::gil_scoped_release release;
    ok = geomfit::image::diff_medians(g.data(), static_cast<std::int64_t>(g.shape(0)),
                                      static_cast<std::int64_t>(g.shape(1)), med, mad);
  }
  if (!ok) return nb::none();
  return nb::make_tuple(med, mad);
}

// ring_many: the grid of a RingQuery (cells' centres cx, cy, cell ids, start, order, the
// half-diagonal) and E ellipses (centres (E, 2), semi-axes (E, 2), cos, sin of their
// angles, tolerances), and the grid's columns nx, origin and cell side (nx <= 0: each
// query scans every cell); with u (E, 6), on_tol (E,) and the grid's points xy and their
// normals (M, 2), only the points on_conic of each ellipse's conic -> (which, idx)
nb::tuple ring_many(D1 cx, D1 cy, I1 cells, I1 start, I1 order, double half, D2 center, D2 semi, D1 ct, D1 st,
                    D1 tol, std::int64_t nx, double lox, double loy, double cell, std::optional<D2> u,
                    std::optional<D1> on_tol, std::optional<D2> xy, std::optional<D2> normal, double cosmin,
                    double f0) {
  const std::size_t nc = cells.shape(0), ne = center.shape(0);
  if (cx.shape(0) != nc || cy.shape(0) != nc) throw std::invalid_argument("cx, cy, cells: one per cell");
  if (center.shape(1) != 2 || semi.shape(0) != ne || semi.shape(1) != 2 || ct.shape(0) != ne ||
      st.shape(0) != ne || tol.shape(0) != ne)
    throw std::invalid_argument("the ellipses' arrays must be (E, 2) and (E,)");
  const std::int64_t ns = static_cast<std::int64_t>(start.shape(0)), no = static_cast<std::int64_t>(order.shape(0));
  const std::int64_t* st_ = start.data();
  for (std::size_t j = 0; j < nc; ++j) {
    const std::int64_t c = cells.data()[j];
    if (c < 0 || c + 1 >= ns || st_[c] < 0 || st_[c] > st_[c + 1] || st_[c + 1] > no)
      throw std::invalid_argument("bad grid");
  }
  for (std::int64_t q = 0; q < no; ++q)
    if (order.data()[q] < 0) throw std::invalid_argument("bad grid");
  // (the dense map of cell ids: where the grid is nx columns of whole rows)
  std::vector<std::int64_t> dense;
  const std::int64_t n_total = ns - 1;
  const bool gridded = nx > 0 && n_total > 0 && n_total % nx == 0 && std::isfinite(lox) && std::isfinite(loy) &&
                       cell > 0 && std::isfinite(cell);
  if (gridded) {
    dense.assign(static_cast<std::size_t>(n_total), -1);
    for (std::size_t j = 0; j < nc; ++j) dense[static_cast<std::size_t>(cells.data()[j])] = static_cast<std::int64_t>(j);
  }
  geomfit::image::RingGrid g{cx.data(), cy.data(), cells.data(), st_, order.data(), static_cast<std::int64_t>(nc), half,
                             gridded ? nx : 0, gridded ? n_total / nx : 0, lox, loy, cell,
                             gridded ? dense.data() : nullptr};
  geomfit::image::OnConicFilter on{};
  const bool filter = u.has_value();
  if (filter) {
    if (!on_tol || !xy || !normal) throw std::invalid_argument("the on-conic test needs u, on_tol, xy and normal");
    if (u->shape(0) != ne || u->shape(1) != 6 || on_tol->shape(0) != ne)
      throw std::invalid_argument("u must be (E, 6) and on_tol (E,)");
    if (xy->shape(1) != 2 || normal->shape(0) != xy->shape(0) || normal->shape(1) != 2)
      throw std::invalid_argument("xy and normal must be (M, 2)");
    const std::int64_t m = static_cast<std::int64_t>(xy->shape(0));
    for (std::int64_t q = 0; q < no; ++q)
      if (order.data()[q] >= m) throw std::invalid_argument("the grid's points are not those of xy");
    on = {u->data(), on_tol->data(), xy->data(), normal->data(), cosmin, f0};
  }
  std::vector<std::int64_t> which, idx;
  {
    nb::gil_scoped_release release;
    geomfit::image::ring_many(g, static_cast<std::int64_t>(ne), center.data(), semi.data(), ct.data(), st.data(),
                              tol.data(), which, idx, filter ? &on : nullptr);
  }
  return nb::make_tuple(to_numpy(which), to_numpy(idx));
}

}  // namespace

void bind_image(nb::module_& m) {
  m.def("edge_nms", &edge_nms, nb::arg("mag"), nb::arg("gx"), nb::arg("gy"), nb::arg("low"),
        nb::arg("high"), nb::arg("border"),
        "non-maximum suppression and hysteresis of the edge detector (geomfit.image.edges)");
  m.def("edge_chains", &edge_chains, nb::arg("rc"), nb::arg("normal"), nb::arg("h"), nb::arg("w"),
        nb::arg("cosmax"), nb::arg("min_length"),
        "ordered chains of edge pixels (geomfit.image.detect.chains.edge_chains)");
  m.def("correlate1d", &correlate1d, nb::arg("a"), nb::arg("weights"), nb::arg("sym"), nb::arg("axis"),
        "1-D correlation along an axis, border replicated (geomfit.image._ndi.correlate1d_nearest)");
  m.def("split_arcs", &split_arcs, nb::arg("phi"), nb::arg("s"), nb::arg("offsets"), nb::arg("rev"),
        nb::arg("inv_radius"), nb::arg("window"), nb::arg("min_points"),
        "chains cut at corners and reversals (geomfit.image.detect.arcs._split_one)");
  m.def("padded", &padded, nb::arg("flat"), nb::arg("sizes"), nb::arg("xy"), nb::arg("max_points"),
        nb::arg("lmax"), "padded batches of index groups (geomfit.image.detect.fits.padded)");
  m.def("pairs_within", &pairs_within, nb::arg("xy"), nb::arg("queries").none(), nb::arg("r"),
        "index pairs of points within a distance (geomfit.image._ndi.pairs_within)");
  m.def("conic_geometry", &conic_geometry, nb::arg("u"), nb::arg("f0"),
        "centres, semi-axes and kinds of conics (geomfit.models.conic.conic_to_ellipse)");
  m.def("agreement_near", &agreement_near, nb::arg("cx"), nb::arg("cy"), nb::arg("half"), nb::arg("ell"),
        nb::arg("ca"), nb::arg("sa"), nb::arg("ea"), nb::arg("ec"), nb::arg("bs"), nb::arg("r_lo"), nb::arg("r_hi"),
        nb::arg("ut"), nb::arg("lo"), nb::arg("hi"), nb::arg("m"), nb::arg("rho"), nb::arg("sxx"), nb::arg("sxy"),
        nb::arg("snx"), nb::arg("sny"), nb::arg("tol"), nb::arg("cosmin"), nb::arg("f0"),
        "arcs' samples against conics (geomfit.image.detect.hypotheses.agreement_near)");
  m.def("diff_medians", &diff_medians, nb::arg("gray"),
        "the medians of the noise estimate (geomfit.image.edges.noise_level)");
  m.def("ring_many", &ring_many, nb::arg("cx"), nb::arg("cy"), nb::arg("cells"), nb::arg("start"),
        nb::arg("order"), nb::arg("half"), nb::arg("center"), nb::arg("semi"), nb::arg("ct"), nb::arg("st"),
        nb::arg("tol"), nb::arg("nx"), nb::arg("lox"), nb::arg("loy"), nb::arg("cell"), nb::arg("u").none(),
        nb::arg("on_tol").none(), nb::arg("xy").none(), nb::arg("normal").none(), nb::arg("cosmin"), nb::arg("f0"),
        "the points near each ellipse's ring (geomfit.image.detect.conics.RingQuery.many), optionally only those "
        "on its conic (RingQuery.many_on_conic)");
  m.def("bridge", &bridge, nb::arg("cx"), nb::arg("cy"), nb::arg("a"), nb::arg("b"), nb::arg("angle"),
        nb::arg("nbins"), nb::arg("pa"), nb::arg("pb"), nb::arg("pts"), nb::arg("h"), nb::arg("w"),
        nb::arg("smooth").none(), nb::arg("sigma"), nb::arg("settings"), nb::arg("need"),
        "the bridge test of an arc pair's ellipse (geomfit.image.detect.evidence.bridge)");
  m.def("convex_pairs", &convex_pairs, nb::arg("x"), nb::arg("nin"), nb::arg("ii"), nb::arg("jj"), nb::arg("tol"),
        "the convexity test of arc pairs (geomfit.image.detect.hypotheses.convex_pairs)");
  m.def("interfered", &interfered, nb::arg("u"), nb::arg("pts"), nb::arg("xy"), nb::arg("r"),
        nb::arg("foreign_dist"), nb::arg("f0"),
        "points of an ellipse with a foreign edge point near (geomfit.image.detect.evidence.interfered)");
  m.def("on_conic_at", &on_conic_at, nb::arg("u"), nb::arg("tol"), nb::arg("which"), nb::arg("idx"), nb::arg("xy"),
        nb::arg("normal"), nb::arg("cosmin"), nb::arg("f0"),
        "(conic, point) index pairs against conics (geomfit.image.detect.conics.on_conic_at)");
  m.def("on_conic", &on_conic, nb::arg("u"), nb::arg("px"), nb::arg("py"), nb::arg("nx"), nb::arg("ny"),
        nb::arg("k"), nb::arg("sr"), nb::arg("sc"), nb::arg("tol"), nb::arg("cosmin"), nb::arg("f0"),
        "points against conics: Sampson distance and normal angle (geomfit.image.detect.conics.on_conic)");
}
