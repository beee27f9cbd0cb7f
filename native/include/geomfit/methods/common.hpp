// What every native method takes and returns (the C++ mirror of methods/_registry.py's
// MethodContext / MethodOutput), and the fixed-point loop shared by the iterative methods.
#pragma once

#include "../linalg.hpp"
#include "../problem.hpp"

namespace geomfit {

// Status codes: src/geomfit/errors.py (Status)
enum StatusCode : int {
  OK = 0, MAX_ITER = 1, TOO_FEW_POINTS = 2, DEGENERATE = 3, NON_FINITE = 4, NUMERICAL = 5,
  NOT_ELLIPSE = 6
};

enum class Init : int { Taubin = 0, HyperLS = 1, Given = 2 };

struct Options {
  double tol = 1e-10;
  int max_iter = 100;
  Init init = Init::Taubin;
  bool stabilized = false;
  bool safeguard = true;
  int inner = 0;      // ml: inner minimizer of J (0 = fns, 1 = heiv, 2 = pgn)
  int starts = 0;     // guaranteed_ellipse: extra start values (0 = the method's default)
  const double* u0 = nullptr;  // start value in the method's coordinates (Init::Given)
  bool hyperaccurate = false;  // the driver applies the hyperaccurate correction after the method
};

template <int n> struct Output {
  Vec<n> u;
  int n_iter = 0;
  int status = OK;
  // corrected points x_hat (N * d, method coordinates) written to Workspace::xh (ml)
  bool has_xhat = false;
};

template <int n> inline void align_sign(Vec<n>& un, const Vec<n>& u) {
  const double s = dot<n>(un, u);
  if (s < 0) for (auto& v : un) v = -v;
}

// Fixed-point iteration u <- update(u) (methods/fns.py fixed_point_loop): the new vector's
// sign is aligned with the old one; stop (OK) when ||u_new - u|| < tol, break down
// (NUMERICAL, last good u kept) where update fails or is not finite, else MAX_ITER.
template <int n, class Update>
inline Output<n> fixed_point_loop(const Vec<n>& u0, const Options& opt, Update&& update) {
  Output<n> out;
  out.u = u0;
  out.status = all_finite<n>(u0) ? MAX_ITER : NUMERICAL;
  if (out.status == NUMERICAL) return out;
  for (int it = 0; it < opt.max_iter; ++it) {
    Vec<n> un;
    const bool ok = update(out.u, un);
    align_sign<n>(un, out.u);
    const bool bad = !ok || !all_finite<n>(un);
    double delta = 0.0;
    for (int i = 0; i < n; ++i) delta += (un[i] - out.u[i]) * (un[i] - out.u[i]);
    delta = std::sqrt(delta);
    ++out.n_iter;
    if (bad) { out.status = NUMERICAL; return out; }
    out.u = un;
    if (delta < opt.tol) { out.status = OK; return out; }
  }
  return out;
}

}  // namespace geomfit
