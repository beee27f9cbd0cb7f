// Method identifiers shared with src/geomfit/_native.py (NATIVE_METHODS) and the dispatch
// from an identifier to the method template.
#pragma once

#include "algebraic.hpp"
#include "ellipse.hpp"
#include "fns.hpp"
#include "heiv.hpp"
#include "ml.hpp"
#include "reweight.hpp"

namespace geomfit {

enum MethodId : int {
  M_LS = 0, M_TAUBIN = 1, M_HYPER_LS = 2, M_FNS = 3, M_ML = 4, M_ITERATIVE_REWEIGHT = 5,
  M_RENORMALIZATION = 6, M_HYPER_RENORMALIZATION = 7, M_HEIV = 8, M_PGN = 9,
  M_DIRECT_ELLIPSE = 10, M_GUARANTEED_ELLIPSE = 11, M_COUNT = 12
};

// Whether the method's result depends on the coordinates only through the LS metric
// (K^T K): those solve their problem on normalized data with Problem::metric set.
inline bool metric_aware(int method) { return method == M_LS || method == M_ITERATIVE_REWEIGHT; }

template <class Model>
Output<Model::n> run_method(int method, const Problem<Model>& p, const Options& opt) {
  switch (method) {
    case M_LS: return ls(p);
    case M_TAUBIN: return taubin(p);
    case M_HYPER_LS: return hyper_ls(p);
    case M_FNS: return fns(p, opt);
    case M_ML: return ml(p, opt);
    case M_ITERATIVE_REWEIGHT: return iterative_reweight(p, opt);
    case M_RENORMALIZATION: return renormalization(p, opt);
    case M_HYPER_RENORMALIZATION: return hyper_renormalization(p, opt);
    case M_HEIV: return heiv(p, opt);
    case M_PGN: return pgn(p, opt);
    case M_DIRECT_ELLIPSE: return direct_ellipse(p, opt);
    case M_GUARANTEED_ELLIPSE: return guaranteed_ellipse(p, opt);
    default: {
      Output<Model::n> out;
      out.u.fill(kNaN);
      out.status = NUMERICAL;
      return out;
    }
  }
}

}  // namespace geomfit
