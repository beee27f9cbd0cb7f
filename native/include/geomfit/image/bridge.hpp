// The bridge test of the detector (geomfit.image.detect.evidence.bridge with
// occluded_bins): how much of the better covered gap between a pair's two arcs on an
// ellipse edge points cover, or occlusion explains.  The same operations in the same
// order as the NumPy code (no FMA; sums as NumPy's pairwise summation; medians as
// numpy.median; ties between gap lengths broken by their order, as a stable sort), so
// the same value.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

namespace geomfit::image {

struct BridgeParams {
  double margin;          // bridge_margin (px); the image shape is ignored when h < 0
  double inside;          // bridge_inside
  double occ_bridge;      // occluded_bridge
  double occ_dist;        // occluded_dist (sigmas)
  double occ_gap_dist;    // occluded_gap_dist (sigmas)
  double occ_edge;        // occluded_edge
  double occ_diff;        // occluded_diff
  double occ_support;     // occluded_support
};

// numpy's pairwise sum of n doubles (numpy.add.reduce of a contiguous float64 array)
inline double np_sum(const double* a, std::size_t n) {
  if (n < 8) {
    double r = 0.0;
    for (std::size_t i = 0; i < n; ++i) r += a[i];
    return r;
  }
  if (n <= 128) {
    double r[8];
    for (int j = 0; j < 8; ++j) r[j] = a[j];
    std::size_t i = 8;
    for (; i < n - (n % 8); i += 8)
      for (std::size_t j = 0; j < 8; ++j) r[j] += a[i + j];
    double s = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
    for (; i < n; ++i) s += a[i];
    return s;
  }
  std::size_t n2 = n / 2;
  n2 -= n2 % 8;
  return np_sum(a, n2) + np_sum(a + n2, n - n2);
}

// numpy.median of v (reordered; NaN when empty or when any value is NaN)
inline double np_median(std::vector<double>& v) {
  const std::size_t n = v.size();
  if (n == 0) return std::numeric_limits<double>::quiet_NaN();
  for (double x : v)
    if (std::isnan(x)) return x;
  const std::size_t h = n / 2;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(h), v.end());
  const double hi = v[h];
  if (n % 2 == 1) return hi;
  const double lo = *std::max_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(h));
  return (0.0 + lo + hi) / 2.0;
}

// geomfit.image._ndi.bilinear_nearest at one point (row r, column c)
inline double bilinear_at(const double* img, std::int64_t h, std::int64_t w, double r, double c) {
  const double r0 = std::floor(r), c0 = std::floor(c);
  const double tr = r - r0, tc = c - c0;
  // NumPy's astype(int64) (x86: NaN and out-of-range values -> INT64_MIN), then np.clip
  auto to_i64 = [](double x) -> std::int64_t {
    if (!(x >= -9.2e18 && x <= 9.2e18)) return std::numeric_limits<std::int64_t>::min();
    return static_cast<std::int64_t>(x);
  };
  auto clampi = [](std::int64_t x, std::int64_t hi) { return x < 0 ? std::int64_t{0} : (x > hi ? hi : x); };
  const std::int64_t ri = to_i64(r0), ci = to_i64(c0);
  const std::int64_t ra = clampi(ri, h - 1), rb = clampi(ri + 1, h - 1);
  const std::int64_t ca = clampi(ci, w - 1), cb = clampi(ci + 1, w - 1);
  const double wr0 = 1.0 - tr, wc0 = 1.0 - tc;
  return img[ra * w + ca] * wr0 * wc0 + img[ra * w + cb] * wr0 * tc + img[rb * w + ca] * tr * wc0 +
         img[rb * w + cb] * tr * tc;
}

// the bin (of nb) of the eccentric anomaly of point (x, y)
inline std::int64_t anomaly_bin(double x, double y, double cx, double cy, double a, double b, double ct, double st,
                                std::int64_t nb) {
  const double pi = 3.141592653589793;
  const double dx = x - cx, dy = y - cy;
  const double t = std::atan2((-st * dx + ct * dy) / b, (ct * dx + st * dy) / a);
  const double f = std::floor((t + pi) / (2.0 * pi) * static_cast<double>(nb));
  // (NumPy: NaN -> INT64_MIN, then the floored remainder)
  std::int64_t k = std::isnan(f) ? std::numeric_limits<std::int64_t>::min() : static_cast<std::int64_t>(f);
  k %= nb;
  if (k < 0) k += nb;
  return k;
}

// occluded_bins: occ (nb,) in bin order
inline void occluded_bins(double cx, double cy, double a, double b, double ct, double st, const double* tc,
                          std::int64_t nb, const double* pa, std::int64_t na, const double* pb, std::int64_t nbp,
                          const double* img, std::int64_t h, std::int64_t w, double sigma, const BridgeParams& p,
                          std::vector<char>& occ) {
  occ.assign(static_cast<std::size_t>(nb), 0);
  const std::int64_t n = na + nbp + nb;
  std::vector<double> vin(static_cast<std::size_t>(n)), vout(static_cast<std::size_t>(n));
  const double d_arc = std::min(p.occ_dist * sigma, 0.5 * b), d_gap = std::min(p.occ_gap_dist * sigma, 0.5 * b);
  for (std::int64_t i = 0; i < n; ++i) {
    double px, py;
    if (i < na) {
      px = pa[2 * i], py = pa[2 * i + 1];
    } else if (i < na + nbp) {
      px = pb[2 * (i - na)], py = pb[2 * (i - na) + 1];
    } else {
      const double t = tc[i - na - nbp];
      px = cx + a * std::cos(t) * ct - b * std::sin(t) * st;
      py = cy + a * std::cos(t) * st + b * std::sin(t) * ct;
    }
    const double d = i < na + nbp ? d_arc : d_gap;
    const double dx = px - cx, dy = py - cy;
    const double gx = (ct * dx + st * dy) / (a * a), gy = (-st * dx + ct * dy) / (b * b);
    double nn = std::hypot(gx, gy);
    nn = (nn > 0 ? nn : 1.0) / d;
    const double nx = (ct * gx - st * gy) / nn, ny = (st * gx + ct * gy) / nn;
    vin[static_cast<std::size_t>(i)] = bilinear_at(img, h, w, py - ny, px - nx);
    vout[static_cast<std::size_t>(i)] = bilinear_at(img, h, w, py + ny, px + nx);
  }
  std::vector<double> tmp(vin.begin(), vin.begin() + na + nbp);
  const double own = np_median(tmp);
  tmp.assign(vout.begin(), vout.begin() + na);
  const double ar0 = np_median(tmp);
  tmp.assign(vout.begin() + na, vout.begin() + na + nbp);
  const double ar1 = np_median(tmp);
  const double contrast = std::fabs(own - (0.0 + ar0 + ar1) / 2.0);
  if (!(contrast > 0)) return;
  for (std::int64_t k = 0; k < nb; ++k) {
    const double vi = vin[static_cast<std::size_t>(na + nbp + k)], vo = vout[static_cast<std::size_t>(na + nbp + k)];
    const double mid = 0.5 * (vi + vo);
    const double lim = p.occ_diff * contrast;
    occ[static_cast<std::size_t>(k)] = (std::fabs(vi - vo) < p.occ_edge * contrast) && (std::fabs(mid - own) > lim) &&
                                       (std::fabs(mid - ar0) > lim) && (std::fabs(mid - ar1) > lim);
  }
}

// bridge: pa (na, 2), pb (nbp, 2), pts (npt, 2) points; nb bins (the caller's _bins);
// has_shape: only the part inside the (h, w) image counts; img (ih, iw) the smoothed
// image or null (no occlusion test); need: NaN for none
inline double bridge(double cx, double cy, double a, double b, double angle, std::int64_t nb, const double* pa,
                     std::int64_t na, const double* pb, std::int64_t nbp, const double* pts, std::int64_t npt,
                     bool has_shape, std::int64_t h, std::int64_t w, const double* img, std::int64_t ih,
                     std::int64_t iw, double sigma, const BridgeParams& p, double need) {
  const double pi = 3.141592653589793;
  const double ct = std::cos(angle), st = std::sin(angle);
  const std::size_t n = static_cast<std::size_t>(nb);
  std::vector<double> tc(n), wt(n), seen(n);
  for (std::size_t i = 0; i < n; ++i) {
    tc[i] = (static_cast<double>(i) + 0.5) / static_cast<double>(nb) * 2.0 * pi - pi;
    wt[i] = std::hypot(a * std::sin(tc[i]), b * std::cos(tc[i]));
    seen[i] = wt[i];
    if (has_shape) {
      const double bx = cx + a * std::cos(tc[i]) * ct - b * std::sin(tc[i]) * st;
      const double by = cy + a * std::cos(tc[i]) * st + b * std::sin(tc[i]) * ct;
      const double m = p.margin;
      const bool in = (bx >= m) && (bx <= static_cast<double>(w - 1) - m) && (by >= m) &&
                      (by <= static_cast<double>(h - 1) - m);
      seen[i] = wt[i] * (in ? 1.0 : 0.0);
    }
  }
  std::vector<char> ends(n, 0), hitp(n, 0);
  for (std::int64_t i = 0; i < na; ++i) ends[static_cast<std::size_t>(anomaly_bin(pa[2 * i], pa[2 * i + 1], cx, cy, a, b, ct, st, nb))] = 1;
  for (std::int64_t i = 0; i < nbp; ++i) ends[static_cast<std::size_t>(anomaly_bin(pb[2 * i], pb[2 * i + 1], cx, cy, a, b, ct, st, nb))] = 1;
  std::size_t first = 0;
  while (first < n && !ends[first]) ++first;
  if (first == n) first = 0;
  std::vector<std::size_t> perm(n);
  std::vector<std::int64_t> lab(n);
  std::int64_t run = 0;
  bool any_free = false;
  for (std::size_t i = 0; i < n; ++i) {
    perm[i] = (i + first) % n;
    run += ends[perm[i]] ? 1 : 0;
    lab[i] = run;
    any_free = any_free || !ends[perm[i]];
  }
  if (!any_free) return 1.0;
  for (std::int64_t i = 0; i < npt; ++i) hitp[static_cast<std::size_t>(anomaly_bin(pts[2 * i], pts[2 * i + 1], cx, cy, a, b, ct, st, nb))] = 1;
  // the runs of free bins (their labels ascending, as numpy.unique)
  std::vector<std::int64_t> runs;
  for (std::size_t i = 0; i < n; ++i)
    if (!ends[perm[i]] && (runs.empty() || runs.back() != lab[i])) runs.push_back(lab[i]);
  std::sort(runs.begin(), runs.end());
  runs.erase(std::unique(runs.begin(), runs.end()), runs.end());
  if (runs.size() < 2) return 1.0;
  std::vector<double> buf;
  buf.reserve(n);
  // the sum of vals over the free bins of run r (in perm order) where pick(bin) holds
  auto run_sum = [&](const std::vector<double>& vals, std::int64_t r, auto pick) {
    buf.clear();
    for (std::size_t i = 0; i < n; ++i)
      if (!ends[perm[i]] && lab[i] == r && pick(perm[i])) buf.push_back(vals[perm[i]]);
    return np_sum(buf.data(), buf.size());
  };
  auto all = [](std::size_t) { return true; };
  std::vector<std::int64_t> top(runs);
  if (runs.size() > 2) {
    std::vector<double> len(runs.size());
    for (std::size_t r = 0; r < runs.size(); ++r) len[r] = -run_sum(wt, runs[r], all);
    std::vector<std::size_t> ord(runs.size());
    for (std::size_t r = 0; r < ord.size(); ++r) ord[r] = r;
    std::stable_sort(ord.begin(), ord.end(), [&](std::size_t x, std::size_t y) { return len[x] < len[y]; });
    top = {runs[ord[0]], runs[ord[1]]};
  }
  auto covered = [&](std::size_t k) { return hitp[k] != 0; };
  if (!std::isnan(need)) {  // edge points alone: enough for the caller's test?
    double best = 0.0;
    for (std::int64_t r : top) {
      const double seen_len = run_sum(seen, r, all);
      if (seen_len > p.inside * run_sum(wt, r, all)) {
        const double c = run_sum(seen, r, covered) / seen_len;
        if (c > best) best = c;
      }
    }
    if (best >= need) return best;
  }
  bool use_occ = false;
  if (img != nullptr && p.occ_bridge <= 1.0) {
    buf.clear();
    for (std::size_t i = 0; i < n; ++i)
      if (hitp[perm[i]]) buf.push_back(wt[perm[i]]);
    const double cov_all = np_sum(buf.data(), buf.size());
    buf.clear();
    for (std::size_t i = 0; i < n; ++i) buf.push_back(wt[perm[i]]);
    use_occ = cov_all / np_sum(buf.data(), buf.size()) >= p.occ_support;
  }
  std::vector<char> occ;
  bool have_occ = false;
  double result = 0.0;
  for (std::size_t q = 0; q < top.size(); ++q) {
    const std::int64_t r = top[q];
    double c = 0.0;
    const double seen_len = run_sum(seen, r, all);
    if (!(seen_len <= p.inside * run_sum(wt, r, all))) {
      c = run_sum(seen, r, covered) / seen_len;
      if (use_occ && c < p.occ_bridge) {
        if (!have_occ) {
          occluded_bins(cx, cy, a, b, ct, st, tc.data(), nb, pa, na, pb, nbp, img, ih, iw, sigma, p, occ);
          have_occ = true;
        }
        const double expl = run_sum(seen, r, [&](std::size_t k) { return hitp[k] != 0 || occ[k] != 0; }) / seen_len;
        if (expl >= p.occ_bridge) c = expl;
      }
    }
    if (q == 0 || c > result) result = c;
  }
  return result;
}

}  // namespace geomfit::image
