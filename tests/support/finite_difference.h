// The central difference (f(v + h) - f(v - h)) / 2h of a loss with respect to one value it
// reads, the reference the gradient tests of common/nn check backward passes against (in
// double, where h = 1e-6 leaves an error of about 1e-9 for smooth losses).
#pragma once

namespace polyak::test {

// `v` is restored afterwards.
template <typename Loss>
double central_difference(double& v, Loss&& loss, double h = 1e-6) {
  const double saved = v;
  v = saved + h;
  const double up = loss();
  v = saved - h;
  const double down = loss();
  v = saved;
  return (up - down) / (2 * h);
}

}  // namespace polyak::test
