// The front end of the ellipse detector in single calls: the edge stage (Gaussian
// derivative gradient, magnitude, non-maximum suppression, hysteresis, sub-pixel
// positions: geomfit.image.edges.edge_points) and the arc stage's per-chain work (the
// unwrapped normal angle, arclength, the split into smooth convex arcs, turnings:
// geomfit.image.detect.arcs).  The NumPy references are in geomfit.image._front_kernels.
//
// Every value is computed by the same operations in the same order as the NumPy code
// (no FMA: this file is compiled without -mfma), so the outputs are bitwise equal.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "geomfit/image/arcs.hpp"
#include "geomfit/image/chains.hpp"
#include "geomfit/image/edges.hpp"
#include "geomfit/image/filters.hpp"

namespace geomfit::image {

// The edge stage.  g: (h, w) row-major; k0 / k1: the (already reversed) Gaussian and
// Gaussian-derivative taps, 2 s + 1 each (k0 symmetric, k1 antisymmetric).
//   rows = k0 along axis 0 of g; gx = k1 along axis 1 of rows; smooth = k0 along axis 1
//   of rows; gy = k0 along axis 1 of (k1 along axis 0 of g); mag = hypot(gx, gy);
//   the pixels of nms_hysteresis; their sub-pixel offset along the normal
//   delta = clip(0.5 (mm - mp) / den, -0.5, 0.5) where den = mm - 2 m0 + mp < 0, else 0.
struct EdgeFront {
  EdgePixels px;
  std::vector<double> x, y;  // sub-pixel positions
};

// mag = hypot(gx, gy) where nms_hysteresis (low, border) can read it, 0 elsewhere: at its
// candidates (mag >= low, at least border from the image's edges; a pixel whose
// gx^2 + gy^2 is below low^2, less a margin for the rounding of both, is none), within
// one pixel of a candidate (a bilinear sample one pixel along a unit normal with both
// components under 1 in size reads no farther) and, for a candidate whose normal has a
// component of size 1 or more, at the four pixels of each of its two samples (the
// indices of bilinear_nearest); everywhere when low <= 0 or NaN.  nms_hysteresis then
// gives what it gives on the full magnitude (a pixel it reads with weight 0 adds 0
// either way).
// (scratch: 2 h w bytes, any content)
inline void gradient_magnitude(const double* gx, const double* gy, std::int64_t h, std::int64_t w, double low,
                               std::int64_t border, double* mag, std::uint8_t* scratch) {
  const std::size_t n = static_cast<std::size_t>(h * w);
  if (!(low > 0) || h < 1 || w < 1) {
    for (std::size_t i = 0; i < n; ++i) mag[i] = std::hypot(gx[i], gy[i]);
    return;
  }
  if (border < 0) border = 0;
  const double thr2 = low > 1e-100 ? low * low * (1.0 - 1e-9) : 0.0;
  std::uint8_t* st = scratch;  // bit 0: computed, bit 1: candidate, bit 2: needed
  std::uint8_t* rowc = scratch + n;
  std::fill(scratch, scratch + 2 * n, std::uint8_t{0});
  std::vector<std::int64_t> axis;      // candidates whose normal has a component of size >= 1
  for (std::int64_t r = border; r < h - border; ++r) {
    const double* x = gx + r * w;
    const double* y = gy + r * w;
    double* m = mag + r * w;
    std::uint8_t* s = st + r * w;
    for (std::int64_t c = border; c < w - border; ++c) {
      if (x[c] * x[c] + y[c] * y[c] < thr2) continue;
      const double m0 = std::hypot(x[c], y[c]);
      m[c] = m0;
      s[c] = 1;
      if (m0 >= low) {
        s[c] = 3;
        if (!(std::fabs(x[c] / m0) < 1.0) || !(std::fabs(y[c] / m0) < 1.0)) axis.push_back(r * w + c);
      }
    }
  }
  // needed: within one pixel of a candidate (rows, then columns)
  for (std::int64_t r = 0; r < h; ++r) {
    const std::uint8_t* s = st + r * w;
    std::uint8_t* o = rowc + r * w;
    for (std::int64_t c = 0; c < w; ++c) {
      const std::uint8_t v = s[c] & 2;
      if (!v) continue;
      o[c] = 1;
      if (c > 0) o[c - 1] = 1;
      if (c + 1 < w) o[c + 1] = 1;
    }
  }
  for (std::int64_t r = 0; r < h; ++r) {
    const std::uint8_t* up = rowc + (r > 0 ? r - 1 : r) * w;
    const std::uint8_t* mid = rowc + r * w;
    const std::uint8_t* dn = rowc + (r + 1 < h ? r + 1 : r) * w;
    std::uint8_t* s = st + r * w;
    for (std::int64_t c = 0; c < w; ++c) s[c] |= static_cast<std::uint8_t>((up[c] | mid[c] | dn[c]) << 2);
  }
  auto clip = [](std::int64_t v, std::int64_t m) { return v < 0 ? 0 : (v > m - 1 ? m - 1 : v); };
  auto mark = [&](double row, double col) {
    if (!std::isfinite(row) || !std::isfinite(col)) return;
    const double r0f = std::floor(row), c0f = std::floor(col);
    const double rhi = static_cast<double>(h), chi = static_cast<double>(w);
    const std::int64_t r0 = static_cast<std::int64_t>(r0f < -1.0 ? -1.0 : (r0f > rhi ? rhi : r0f));
    const std::int64_t c0 = static_cast<std::int64_t>(c0f < -1.0 ? -1.0 : (c0f > chi ? chi : c0f));
    const std::int64_t rr[2] = {clip(r0, h), clip(r0 + 1, h)}, cc[2] = {clip(c0, w), clip(c0 + 1, w)};
    for (std::int64_t i : rr)
      for (std::int64_t j : cc) st[static_cast<std::size_t>(i * w + j)] |= 4;
  };
  for (std::int64_t k : axis) {
    const double m0 = mag[k], nx = gx[k] / m0, ny = gy[k] / m0;
    const double rf = static_cast<double>(k / w), cf = static_cast<double>(k % w);
    mark(rf + ny, cf + nx);
    mark(rf - ny, cf - nx);
  }
  for (std::size_t k = 0; k < n; ++k) {
    const std::uint8_t s = st[k];
    if (s & 1) continue;
    mag[k] = (s & 4) ? std::hypot(gx[k], gy[k]) : 0.0;
  }
}


// (smooth: (h, w), written; a, gx, gy: (h, w) and scratch: 2 h w bytes, the caller's
// working memory, so that the caller's allocator (NumPy's, with its huge pages for large
// arrays) provides it)
inline EdgeFront edge_front(const double* g, std::int64_t h, std::int64_t w, const double* k0,
                            const double* k1, std::int64_t s, double low, double high, std::int64_t border,
                            double* smooth, double* a, double* gx, double* gy, std::uint8_t* scratch) {
  EdgeFront out;
  correlate1d_nearest(g, h, w, k0, s, 1, 0, a);        // rows
  correlate1d_nearest(a, h, w, k1, s, -1, 1, gx);      // gx
  correlate1d_nearest(a, h, w, k0, s, 1, 1, smooth);   // smooth
  correlate1d_nearest(g, h, w, k1, s, -1, 0, a);       // d/dy of g
  correlate1d_nearest(a, h, w, k0, s, 1, 1, gy);       // gy
  gradient_magnitude(gx, gy, h, w, low, border, a, scratch);  // mag
  out.px = nms_hysteresis(a, gx, gy, h, w, low, high, border);
  const std::size_t m = out.px.r.size();
  out.x.resize(m);
  out.y.resize(m);
  for (std::size_t i = 0; i < m; ++i) {
    const double m0 = out.px.m0[i], mp = out.px.mp[i], mm = out.px.mm[i];
    const double den = mm - 2.0 * m0 + mp;
    double delta = den < 0 ? 0.5 * (mm - mp) / den : 0.0;
    if (std::isnan(delta)) {
      // (np.clip keeps NaN)
    } else if (delta < -0.5) {
      delta = -0.5;
    } else if (delta > 0.5) {
      delta = 0.5;
    }
    out.x[i] = static_cast<double>(out.px.c[i]) + delta * out.px.nx[i];
    out.y[i] = static_cast<double>(out.px.r[i]) + delta * out.px.ny[i];
  }
  return out;
}

// NumPy's float remainder (np.mod: the sign of the divisor)
inline double py_mod(double a, double b) {
  double mod = std::fmod(a, b);
  if (mod != 0.0) {
    if ((b < 0) != (mod < 0)) mod += b;
  } else {
    mod = std::copysign(0.0, b);
  }
  return mod;
}

// np.unwrap(ang[idx[0..n)]) into phi (period 2 pi)
inline void unwrap_gather(const double* ang, const std::int64_t* idx, std::int64_t n, double* phi) {
  constexpr double kPi = 3.141592653589793;  // (numpy.pi)
  constexpr double kPeriod = 2 * kPi;
  if (n <= 0) return;
  phi[0] = ang[idx[0]];
  double cum = 0.0;
  for (std::int64_t i = 1; i < n; ++i) {
    const double p = ang[idx[i]];
    const double dd = p - ang[idx[i - 1]];
    double ddmod = py_mod(dd - -kPi, kPeriod) + -kPi;
    if (ddmod == -kPi && dd > 0) ddmod = kPi;
    double corr = ddmod - dd;
    if (std::fabs(dd) < kPi) corr = 0.0;
    cum = i == 1 ? corr : cum + corr;
    phi[i] = p + cum;
  }
}

// The arcs of the chains: chain c is idx[off[c] .. off[c + 1]) (>= min_points points).
// Per chain: phi the unwrapped angle ang of its points (smoothed along the chain by the
// symmetric taps ks, 2 ss + 1 of them, border replicated, where smooth[c]), s the
// arclength of its points xy (sqrt(dx^2 + dy^2) summed in order); a chain with no corner,
// no reversal beyond rev[c] and no more than a full turn is one arc, another is cut by
// split_one.  Each arc: its chain, [start, stop), turning |phi[stop-1] - phi[start]| and
// length s[stop-1] - s[start].  Returns false (nothing emitted) where a value of phi or s
// is not finite (the caller runs the NumPy code).
struct ArcPieces {
  std::vector<std::int64_t> chain, start, stop;
  std::vector<double> turning, length;
};

inline bool arc_pieces(const std::int64_t* idx, const std::int64_t* off, std::int64_t nc, const double* ang,
                       const double* xy, const double* rev, const std::uint8_t* smooth, const double* ks,
                       std::int64_t ss, double inv_radius, double max_reversal, std::int64_t window,
                       std::int64_t min_points, ArcPieces& out) {
  std::vector<double> phi, raw, s, q;
  constexpr double kPi = 3.141592653589793;
  const double full_turn = 2 * kPi + 0.3;
  for (std::int64_t c = 0; c < nc; ++c) {
    const std::int64_t* ix = idx + off[c];
    const std::int64_t n = off[c + 1] - off[c];
    const std::size_t un = static_cast<std::size_t>(n);
    phi.resize(un);
    s.resize(un);
    unwrap_gather(ang, ix, n, phi.data());
    if (smooth[c]) {
      raw.assign(phi.begin(), phi.end());
      correlate1d_nearest(raw.data(), 1, n, ks, ss, 1, 1, phi.data());
    }
    if (n > 0) s[0] = 0.0;
    for (std::int64_t i = 1; i < n; ++i) {
      const double dx = xy[2 * ix[i]] - xy[2 * ix[i - 1]];
      const double dy = xy[2 * ix[i] + 1] - xy[2 * ix[i - 1] + 1];
      const double d = std::sqrt(dx * dx + dy * dy);
      s[static_cast<std::size_t>(i)] = i == 1 ? d : s[static_cast<std::size_t>(i - 1)] + d;
    }
    for (std::int64_t i = 0; i < n; ++i)
      if (!std::isfinite(phi[static_cast<std::size_t>(i)]) || !std::isfinite(s[static_cast<std::size_t>(i)]))
        return false;
    const double r_lim = std::isnan(rev[c]) ? max_reversal : rev[c];
    // whole: no corner, no reversal beyond r_lim, no more than a full turn
    bool simple = true;
    const std::int64_t k = window;
    for (std::int64_t i = 0; simple && i + 2 * k < n; ++i) {
      const double dphi = std::fabs(phi[static_cast<std::size_t>(i + 2 * k)] - phi[static_cast<std::size_t>(i)]);
      const double ds0 = s[static_cast<std::size_t>(i + 2 * k)] - s[static_cast<std::size_t>(i)];
      const double ds = ds0 > 1e-9 ? ds0 : 1e-9;  // (np.maximum)
      if (dphi / ds > inv_radius) simple = false;
    }
    if (simple && n > 0) {
      const double sgn = phi[un - 1] >= phi[0] ? 1.0 : -1.0;
      q.resize(un);
      double qmin = 0.0, run = 0.0;
      for (std::int64_t i = 0; i < n; ++i) {
        const double qi = sgn * (phi[static_cast<std::size_t>(i)] - phi[0]);
        q[static_cast<std::size_t>(i)] = qi;
        qmin = i == 0 ? qi : (qi < qmin ? qi : qmin);
        run = i == 0 ? qi : (qi > run ? qi : run);
        if (run - qi > r_lim) simple = false;
      }
      for (std::int64_t i = 0; simple && i < n; ++i)
        if (q[static_cast<std::size_t>(i)] - qmin > full_turn) simple = false;
    }
    auto emit = [&](std::int64_t a, std::int64_t b) {
      out.chain.push_back(c);
      out.start.push_back(a);
      out.stop.push_back(b);
      out.turning.push_back(std::fabs(phi[static_cast<std::size_t>(b - 1)] - phi[static_cast<std::size_t>(a)]));
      out.length.push_back(s[static_cast<std::size_t>(b - 1)] - s[static_cast<std::size_t>(a)]);
    };
    if (simple) {
      if (n > 0) emit(0, n);
      continue;
    }
    for (const auto& [a, b] : split_one(phi.data(), s.data(), n, inv_radius, r_lim, window, min_points)) emit(a, b);
  }
  return true;
}

// |np.unwrap(ang[chain])[-1] - ang[chain[0]]| of each chain idx[off[c] .. off[c + 1])
// (0 for an empty one)
inline void chain_turnings(const std::int64_t* idx, const std::int64_t* off, std::int64_t nc, const double* ang,
                           double* out) {
  std::vector<double> phi;
  for (std::int64_t c = 0; c < nc; ++c) {
    const std::int64_t n = off[c + 1] - off[c];
    if (n <= 0) {
      out[c] = 0.0;
      continue;
    }
    phi.resize(static_cast<std::size_t>(n));
    unwrap_gather(ang, idx + off[c], n, phi.data());
    out[c] = std::fabs(phi[static_cast<std::size_t>(n - 1)] - phi[0]);
  }
}

// The joins of geomfit.image.detect.chains.join_chains: chains idx[off[c] .. off[c + 1])
// (nc of them), candidate end pairs (p[k], q[k]) at distance dist[k] (end 2 c: the start
// of chain c, 2 c + 1 its end).  Closest pair first (a stable sort by dist), each end
// joined at most once and no loop closed; then each group of joined chains walked from
// one free end to the other (groups in the order of their first chain), every chain in
// its direction of travel.  Joined chains of at least min_length points are appended to
// out (offsets in out_off, starting with 0).
inline void join_walk(const std::int64_t* idx, const std::int64_t* off, std::int64_t nc, const std::int64_t* p,
                      const std::int64_t* q, const double* dist, std::int64_t np_, std::int64_t min_length,
                      std::vector<std::int64_t>& out, std::vector<std::int64_t>& out_off) {
  std::vector<std::int64_t> order(static_cast<std::size_t>(np_));
  for (std::int64_t k = 0; k < np_; ++k) order[static_cast<std::size_t>(k)] = k;
  std::stable_sort(order.begin(), order.end(), [dist](std::int64_t a, std::int64_t b) { return dist[a] < dist[b]; });
  std::vector<std::int64_t> mate(static_cast<std::size_t>(2 * nc), -1), root(static_cast<std::size_t>(nc));
  for (std::int64_t c = 0; c < nc; ++c) root[static_cast<std::size_t>(c)] = c;
  auto find = [&root](std::int64_t c) {
    while (root[static_cast<std::size_t>(c)] != c) {
      root[static_cast<std::size_t>(c)] = root[static_cast<std::size_t>(root[static_cast<std::size_t>(c)])];
      c = root[static_cast<std::size_t>(c)];
    }
    return c;
  };
  for (std::int64_t k : order) {
    const std::int64_t a = p[k], b = q[k];
    if (mate[static_cast<std::size_t>(a)] >= 0 || mate[static_cast<std::size_t>(b)] >= 0) continue;
    const std::int64_t ra = find(a / 2), rb = find(b / 2);
    if (ra == rb) continue;  // (would close a loop)
    root[static_cast<std::size_t>(ra)] = rb;
    mate[static_cast<std::size_t>(a)] = b;
    mate[static_cast<std::size_t>(b)] = a;
  }
  std::vector<char> seen(static_cast<std::size_t>(nc), 0);
  out_off.assign(1, 0);
  for (std::int64_t c = 0; c < nc; ++c) {
    if (seen[static_cast<std::size_t>(c)]) continue;
    std::int64_t end = 2 * c;  // to a free end of this group
    while (mate[static_cast<std::size_t>(end)] >= 0) end = mate[static_cast<std::size_t>(end)] ^ 1;
    const std::size_t first = out.size();
    for (std::int64_t start = end;;) {
      const std::int64_t cc = start / 2;
      seen[static_cast<std::size_t>(cc)] = 1;
      const std::int64_t lo = off[cc], hi = off[cc + 1];
      if (start % 2 == 0) {
        for (std::int64_t i = lo; i < hi; ++i) out.push_back(idx[i]);
      } else {
        for (std::int64_t i = hi - 1; i >= lo; --i) out.push_back(idx[i]);
      }
      const std::int64_t nxt = mate[static_cast<std::size_t>(start ^ 1)];
      if (nxt < 0) break;
      start = nxt;
    }
    if (static_cast<std::int64_t>(out.size() - first) >= min_length) {
      out_off.push_back(static_cast<std::int64_t>(out.size()));
    } else {
      out.resize(first);
    }
  }
}

// The chains of geomfit.image.detect.chains.edge_chains (the result of edge_chains in
// chains.hpp) with the work over the edge pixels only, not over every pixel of the
// image: for edge pixels given in raster order (rc (m, 2) strictly increasing in
// r * w + c, each inside the (h, w) image), the links of each pixel to its four forward
// neighbours (the same tests of the same values), the diagonal links that short-cut an
// L-shaped pair dropped, the links listed direction by direction in raster order; then
// chains_from_links (chains.hpp): junctions cut out, components, seeds and the walk.
// Returns false (nothing computed) for pixels not in raster order or outside the image:
// the caller runs the other kernel.
inline bool edge_chains_sparse(const std::int64_t* rc, const double* normal, std::int64_t m, std::int64_t h,
                               std::int64_t w, double cosmax, std::int64_t min_length,
                               std::vector<std::int64_t>& nodes, std::vector<std::int64_t>& offsets) {
  nodes.clear();
  offsets.assign(1, 0);
  if (m <= 0) return true;
  if (m >= (std::int64_t{1} << 31) - 1) return false;
  const std::int64_t W = w + 2, H = h + 2;
  for (std::int64_t k = 0; k < m; ++k) {
    const std::int64_t r = rc[2 * k], c = rc[2 * k + 1];
    if (r < 0 || r >= h || c < 0 || c >= w) return false;
    if (k > 0 && r * w + c <= rc[2 * k - 2] * w + rc[2 * k - 1]) return false;
  }
  auto at = [W](std::int64_t r, std::int64_t c) { return static_cast<std::size_t>(r * W + c); };
  std::vector<std::int32_t> idx(static_cast<std::size_t>(H * W), -1);
  for (std::int64_t k = 0; k < m; ++k) idx[at(rc[2 * k] + 1, rc[2 * k + 1] + 1)] = static_cast<std::int32_t>(k);
  const std::size_t mm = static_cast<std::size_t>(m);
  static const int DR[4] = {0, 1, 1, 1}, DC[4] = {1, 0, 1, -1};
  std::vector<unsigned char> bits(mm, 0);  // bit d: the link in direction d accepted
  for (int d = 0; d < 4; ++d) {
    const double hyp = std::hypot(static_cast<double>(DR[d]), static_cast<double>(DC[d]));
    const double offx = static_cast<double>(DC[d]) / hyp, offy = static_cast<double>(DR[d]) / hyp;
    for (std::int64_t k = 0; k < m; ++k) {
      const std::int64_t j = idx[at(rc[2 * k] + 1 + DR[d], rc[2 * k + 1] + 1 + DC[d])];
      if (j < 0) continue;
      const double ax = normal[2 * k], ay = normal[2 * k + 1];
      const double dot = ax * normal[2 * j] + ay * normal[2 * j + 1];
      const bool along = std::fabs(ax * offx + ay * offy) < 0.92;
      if (dot >= cosmax && along) bits[static_cast<std::size_t>(k)] |= static_cast<unsigned char>(1u << d);
    }
  }
  auto has = [&](std::int64_t r, std::int64_t c, int d) {  // (padded coordinates)
    const std::int32_t j = idx[at(r, c)];
    return j >= 0 && ((bits[static_cast<std::size_t>(j)] >> d) & 1u) != 0;
  };
  std::vector<unsigned char> keep(mm, 0);
  for (std::int64_t k = 0; k < m; ++k) {
    const std::int64_t r = rc[2 * k] + 1, c = rc[2 * k + 1] + 1;  // (1 <= r <= h, 1 <= c <= w)
    unsigned char b = bits[static_cast<std::size_t>(k)];
    if ((b & 4u) && ((has(r, c, 0) && has(r, c + 1, 1)) || (has(r, c, 1) && has(r + 1, c, 0)))) b &= 0xFBu;
    if ((b & 8u) && ((has(r, c - 1, 0) && has(r, c - 1, 1)) || (has(r, c, 1) && has(r + 1, c - 1, 0)))) b &= 0xF7u;
    keep[static_cast<std::size_t>(k)] = b;
  }
  std::vector<std::int64_t> li, lj;
  for (int d = 0; d < 4; ++d)
    for (std::int64_t k = 0; k < m; ++k) {
      if (!((keep[static_cast<std::size_t>(k)] >> d) & 1u)) continue;
      li.push_back(k);
      lj.push_back(idx[at(rc[2 * k] + 1 + DR[d], rc[2 * k + 1] + 1 + DC[d])]);
    }
  chains_from_links(mm, li, lj, min_length, nodes, offsets);
  return true;
}

}  // namespace geomfit::image
