// PLACEHOLDER: kernels not yet written (src/geomfit/_native.py lists the methods that have one).
#pragma once

#include "fns.hpp"

namespace geomfit {

template <class Model> Output<Model::n> ml(const Problem<Model>&, const Options&) {
  Output<Model::n> out; out.u.fill(kNaN); out.status = NUMERICAL; return out;
}

}  // namespace geomfit
