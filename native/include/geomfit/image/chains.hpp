// Chain stage of the ellipse detector: 8-neighbour links between edge pixels, junctions
// cut out, loops opened, each chain ordered along the curve
// (geomfit.image.detect.chains.edge_chains).
//
// The output is that of the NumPy code: the chains in the order of their smallest pixel
// index, each from its seed (its first end pixel in index order, or for a loop its first
// pixel, the loop opened at that pixel's first link), at least min_length pixels.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <vector>

namespace geomfit::image {

struct ChainList {
  std::vector<std::int64_t> nodes;    // the chains' pixel indices, one chain after the other
  std::vector<std::int64_t> offsets;  // (n_chains + 1): chain k is nodes[offsets[k]:offsets[k+1]]
};

// The chains of the links (li[e], lj[e]) between m edge pixels, appended to nodes /
// offsets (offsets holding its leading 0): junction pixels (three or more links) cut out,
// the components from their smallest node, each walked from its seed (its smallest end
// pixel, else its smallest pixel: a loop opened at that pixel's first link in the list);
// components of fewer than min_length pixels dropped.  Shared by edge_chains here and
// edge_chains_sparse (front.hpp), which differ only in how they find the links.
inline void chains_from_links(std::size_t mm, const std::vector<std::int64_t>& li, const std::vector<std::int64_t>& lj,
                              std::int64_t min_length, std::vector<std::int64_t>& nodes,
                              std::vector<std::int64_t>& offsets) {
  std::vector<std::int64_t> deg(mm, 0);
  for (std::size_t e = 0; e < li.size(); ++e) {
    ++deg[static_cast<std::size_t>(li[e])];
    ++deg[static_cast<std::size_t>(lj[e])];
  }
  std::vector<std::int64_t> ki, kj;  // the links kept: neither end a junction
  for (std::size_t e = 0; e < li.size(); ++e)
    if (deg[static_cast<std::size_t>(li[e])] < 3 && deg[static_cast<std::size_t>(lj[e])] < 3) {
      ki.push_back(li[e]);
      kj.push_back(lj[e]);
    }
  std::vector<std::int64_t> nb(2 * mm, -1), nlink(2 * mm, -1);  // two neighbours (and link ids)
  std::fill(deg.begin(), deg.end(), 0);
  auto add = [&](std::int64_t a, std::int64_t b, std::int64_t e) {
    const std::size_t s = static_cast<std::size_t>(a);
    nb[2 * s + static_cast<std::size_t>(deg[s])] = b;
    nlink[2 * s + static_cast<std::size_t>(deg[s])] = e;
    ++deg[s];
  };
  for (std::size_t e = 0; e < ki.size(); ++e) {
    add(ki[e], kj[e], static_cast<std::int64_t>(e));
    add(kj[e], ki[e], static_cast<std::int64_t>(e));
  }
  std::vector<char> seen(mm, 0);
  std::vector<std::int64_t> stack;
  for (std::size_t s = 0; s < mm; ++s) {
    if (seen[s]) continue;
    std::int64_t size = 0, seed = -1;
    stack.assign(1, static_cast<std::int64_t>(s));
    seen[s] = 1;
    while (!stack.empty()) {
      const std::int64_t a = stack.back();
      stack.pop_back();
      ++size;
      const std::size_t ua = static_cast<std::size_t>(a);
      if (deg[ua] == 1 && (seed < 0 || a < seed)) seed = a;
      for (std::int64_t t = 0; t < deg[ua]; ++t) {
        const std::int64_t b = nb[2 * ua + static_cast<std::size_t>(t)];
        if (!seen[static_cast<std::size_t>(b)]) {
          seen[static_cast<std::size_t>(b)] = 1;
          stack.push_back(b);
        }
      }
    }
    if (size < min_length) continue;
    std::int64_t cut = -1;  // the link opened in a loop
    if (seed < 0) {
      seed = static_cast<std::int64_t>(s);  // (the smallest node)
      if (deg[s] == 2) {
        const std::int64_t e0 = nlink[2 * s], e1 = nlink[2 * s + 1];
        cut = e0 < e1 ? e0 : e1;  // its first link in the list
      }
    }
    std::int64_t prev_link = cut, a = seed;  // the walk from the seed along the path
    for (std::int64_t step = 0; step < size; ++step) {
      nodes.push_back(a);
      const std::size_t ua = static_cast<std::size_t>(a);
      std::int64_t next = -1, via = -1;
      for (std::int64_t t = 0; t < deg[ua]; ++t) {
        const std::int64_t e = nlink[2 * ua + static_cast<std::size_t>(t)];
        if (e != prev_link && e != cut) {
          next = nb[2 * ua + static_cast<std::size_t>(t)];
          via = e;
          break;
        }
      }
      if (next < 0) break;
      prev_link = via;
      a = next;
    }
    offsets.push_back(static_cast<std::int64_t>(nodes.size()));
  }
}

// rc: (m, 2) pixel (row, col), every one inside an (h, w) image and each pixel at most
// once; normal: (m, 2) unit gradient directions.  cosmax: cos of the largest angle between
// linked normals.
inline ChainList edge_chains(const std::int64_t* rc, const double* normal, std::int64_t m,
                             std::int64_t h, std::int64_t w, double cosmax,
                             std::int64_t min_length) {
  ChainList out;
  out.offsets.push_back(0);
  if (m <= 0) return out;
  const std::int64_t W = w + 2, H = h + 2;
  auto at = [W](std::int64_t r, std::int64_t c) { return static_cast<std::size_t>(r * W + c); };
  std::vector<std::int64_t> idx(static_cast<std::size_t>(H * W), -1);
  for (std::int64_t k = 0; k < m; ++k) {
    const std::int64_t r = rc[2 * k], c = rc[2 * k + 1];
    if (r < 0 || r >= h || c < 0 || c >= w) throw std::invalid_argument("edge pixel outside the image");
    if (idx[at(r + 1, c + 1)] >= 0) throw std::invalid_argument("edge pixel given twice");
    idx[at(r + 1, c + 1)] = k;
  }
  // the accepted links of each direction, as grids over the padded image
  static const int DR[4] = {0, 1, 1, 1}, DC[4] = {1, 0, 1, -1};
  std::vector<unsigned char> grid(static_cast<std::size_t>(H * W), 0);  // bit d: link in direction d
  for (int d = 0; d < 4; ++d) {
    const double hyp = std::hypot(static_cast<double>(DR[d]), static_cast<double>(DC[d]));
    const double offx = static_cast<double>(DC[d]) / hyp, offy = static_cast<double>(DR[d]) / hyp;
    for (std::int64_t k = 0; k < m; ++k) {
      const std::int64_t r = rc[2 * k] + 1, c = rc[2 * k + 1] + 1;
      const std::int64_t j = idx[at(r + DR[d], c + DC[d])];
      if (j < 0) continue;
      const double ax = normal[2 * k], ay = normal[2 * k + 1];
      const double dot = ax * normal[2 * j] + ay * normal[2 * j + 1];
      const bool along = std::fabs(ax * offx + ay * offy) < 0.92;
      if (dot >= cosmax && along) grid[at(r, c)] |= static_cast<unsigned char>(1u << d);
    }
  }
  auto has = [&](std::int64_t r, std::int64_t c, int d) {
    if (r < 0 || r >= H || c < 0 || c >= W) return false;
    return ((grid[at(r, c)] >> d) & 1u) != 0;
  };
  // diagonal links that short-cut an L-shaped pair of orthogonal links are dropped
  std::vector<unsigned char> drop(static_cast<std::size_t>(H * W), 0);
  for (std::int64_t r = 0; r + 1 < H; ++r)
    for (std::int64_t c = 0; c + 1 < W; ++c) {
      if (has(r, c, 2) && ((has(r, c, 0) && has(r, c + 1, 1)) || (has(r, c, 1) && has(r + 1, c, 0))))
        drop[at(r, c)] |= 4u;
      if (c >= 1 && has(r, c, 3) &&
          ((has(r, c - 1, 0) && has(r, c - 1, 1)) || (has(r, c, 1) && has(r + 1, c - 1, 0))))
        drop[at(r, c)] |= 8u;
    }
  // the links, in the NumPy order: direction by direction, raster order within
  std::vector<std::int64_t> li, lj;
  for (int d = 0; d < 4; ++d)
    for (std::int64_t r = 0; r < H; ++r)
      for (std::int64_t c = 0; c < W; ++c) {
        const std::size_t a = at(r, c);
        if (!((grid[a] >> d) & 1u) || ((drop[a] >> d) & 1u)) continue;
        li.push_back(idx[a]);
        lj.push_back(idx[at(r + DR[d], c + DC[d])]);
      }
  chains_from_links(static_cast<std::size_t>(m), li, lj, min_length, out.nodes, out.offsets);
  return out;
}

}  // namespace geomfit::image
