// The Gaussian (derivative) filters of the edge detector: a 1-D correlation of a 2-D
// image along one axis, the border replicated (geomfit.image._ndi.correlate1d_nearest,
// itself scipy.ndimage.correlate1d(mode="nearest")).  The summation order is NumPy's and
// SciPy's: the centre tap, then the pairs of taps from the outermost in, each pair summed
// (symmetric weights) or subtracted (antisymmetric) before its product; no FMA.  And the
// two medians of the noise estimate (geomfit.image.edges.noise_level).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

namespace geomfit::image {

// a, out: (h, w) row-major; weights: 2 s + 1 taps; sym: +1 symmetric, -1 antisymmetric
inline void correlate1d_nearest(const double* a, std::int64_t h, std::int64_t w, const double* weights,
                                std::int64_t s, int sym, int axis, double* out) {
  if (h <= 0 || w <= 0) return;
  const double wc = weights[s];
  if (axis == 1) {  // along each row
    std::vector<double> pad(static_cast<std::size_t>(w + 2 * s));
    for (std::int64_t r = 0; r < h; ++r) {
      const double* row = a + r * w;
      for (std::int64_t i = 0; i < s; ++i) {
        pad[static_cast<std::size_t>(i)] = row[0];
        pad[static_cast<std::size_t>(s + w + i)] = row[w - 1];
      }
      std::copy(row, row + w, pad.begin() + s);
      double* o = out + r * w;
      const double* p = pad.data() + s;
      for (std::int64_t c = 0; c < w; ++c) o[c] = p[c] * wc;
      for (std::int64_t k = s; k > 0; --k) {
        const double wk = weights[s - k];
        if (sym > 0)
          for (std::int64_t c = 0; c < w; ++c) o[c] += (p[c - k] + p[c + k]) * wk;
        else
          for (std::int64_t c = 0; c < w; ++c) o[c] += (p[c - k] - p[c + k]) * wk;
      }
    }
    return;
  }
  // along each column: whole rows at a time (row indices clamped)
  auto row = [&](std::int64_t r) { return a + std::clamp<std::int64_t>(r, 0, h - 1) * w; };
  for (std::int64_t r = 0; r < h; ++r) {
    double* o = out + r * w;
    const double* mid = a + r * w;
    for (std::int64_t c = 0; c < w; ++c) o[c] = mid[c] * wc;
    for (std::int64_t k = s; k > 0; --k) {
      const double wk = weights[s - k];
      const double* lo = row(r - k);
      const double* hi = row(r + k);
      if (sym > 0)
        for (std::int64_t c = 0; c < w; ++c) o[c] += (lo[c] + hi[c]) * wk;
      else
        for (std::int64_t c = 0; c < w; ++c) o[c] += (lo[c] - hi[c]) * wk;
    }
  }
}

}  // namespace geomfit::image

namespace geomfit::image {

// The values of ranks r and r + 1 (0-based, r + 1 < n) of v (no NaN): one histogram of
// the top 16 bits of an order-preserving key of each value, then nth_element among the
// values of the one or two buckets holding those ranks (the ranks are adjacent: no value
// lies in a bucket between them).  The order is that of the values (-0.0 and 0.0, equal,
// may come in either order, as in NumPy's partition).
inline std::uint64_t order_key(double x) {
  std::uint64_t k;
  std::memcpy(&k, &x, sizeof k);
  return (k >> 63) != 0 ? ~k : (k | (std::uint64_t{1} << 63));
}

inline void adjacent_ranks(const std::vector<double>& v, std::size_t r, double& lo, double& hi) {
  std::vector<std::size_t> hist(std::size_t{1} << 16, 0);
  for (double x : v) ++hist[order_key(x) >> 48];
  std::size_t cum = 0, base = 0, b0 = 0, b1 = 0;
  bool found0 = false;
  for (std::size_t h = 0; h < hist.size(); ++h) {
    if (!found0 && cum + hist[h] > r) {
      found0 = true;
      b0 = h;
      base = cum;
    }
    if (found0 && cum + hist[h] > r + 1) {
      b1 = h;
      break;
    }
    cum += hist[h];
  }
  std::vector<double> sel;
  sel.reserve(hist[b0] + (b1 != b0 ? hist[b1] : 0));
  for (double x : v) {
    const std::size_t h = static_cast<std::size_t>(order_key(x) >> 48);
    if (h == b0 || h == b1) sel.push_back(x);
  }
  const std::size_t k = r - base;
  std::nth_element(sel.begin(), sel.begin() + static_cast<std::ptrdiff_t>(k), sel.end());
  lo = sel[k];
  hi = *std::min_element(sel.begin() + static_cast<std::ptrdiff_t>(k) + 1, sel.end());
}

// The median of v (n >= 1, no NaN) as NumPy's median computes it: the middle value, or the
// mean (a + b) / 2 of the two middle ones.
inline double median_of(const std::vector<double>& v) {
  const std::size_t n = v.size(), h = n / 2;
  if (n == 1) return v[0];
  double lo = 0.0, hi = 0.0;
  adjacent_ranks(v, n % 2 == 1 ? h : h - 1, lo, hi);
  return n % 2 == 1 ? lo : (lo + hi) / 2.0;
}

// The noise estimate's two medians (geomfit.image.edges.noise_level): of the finite
// differences d of neighbouring pixels (along columns and rows) and of |d - median|.
// Returns false when no difference is finite.
inline bool diff_medians(const double* g, std::int64_t h, std::int64_t w, double& med, double& mad) {
  std::vector<double> d;
  d.reserve(static_cast<std::size_t>(2 * h * w));
  for (std::int64_t r = 0; r + 1 < h; ++r)
    for (std::int64_t c = 0; c < w; ++c) {
      const double x = g[(r + 1) * w + c] - g[r * w + c];
      if (std::isfinite(x)) d.push_back(x);
    }
  for (std::int64_t r = 0; r < h; ++r)
    for (std::int64_t c = 0; c + 1 < w; ++c) {
      const double x = g[r * w + c + 1] - g[r * w + c];
      if (std::isfinite(x)) d.push_back(x);
    }
  if (d.empty()) return false;
  med = median_of(d);
  for (double& x : d) x = std::fabs(x - med);  // (in place: d is not needed any more)
  mad = median_of(d);
  return true;
}

}  // namespace geomfit::image
