#include "learner/random_shift.h"

#include <algorithm>
#include <stdexcept>
#include <string>

namespace polyak::learner {

void random_shift(const Eigen::Ref<const Eigen::MatrixXf>& in, const nn::ImageShape& shape, int pad, Rng& rng,
                  Eigen::Ref<Eigen::MatrixXf> out) {
  if (pad < 0) throw std::invalid_argument("random_shift: pad must be >= 0, got " + std::to_string(pad));
  if (in.rows() != shape.size() || out.rows() != in.rows() || out.cols() != in.cols()) {
    throw std::invalid_argument("random_shift: images of " + std::to_string(in.rows()) + " values into " +
                                std::to_string(out.rows()) + " x " + std::to_string(out.cols()) + " for shape " +
                                std::to_string(shape.height) + " x " + std::to_string(shape.width) + " x " +
                                std::to_string(shape.channels));
  }
  const int h = shape.height, w = shape.width, c = shape.channels;
  for (Eigen::Index j = 0; j < in.cols(); ++j) {
    const int dy = int(rng.below(uint64_t(2 * pad + 1))) - pad;
    const int dx = int(rng.below(uint64_t(2 * pad + 1))) - pad;
    const float* src = in.data() + j * in.outerStride();
    float* dst = out.data() + j * out.outerStride();
    for (int y = 0; y < h; ++y) {
      const int sy = std::clamp(y + dy, 0, h - 1);
      for (int x = 0; x < w; ++x) {
        const int sx = std::clamp(x + dx, 0, w - 1);
        std::copy_n(src + (sy * w + sx) * c, c, dst + (y * w + x) * c);
      }
    }
  }
}

}  // namespace polyak::learner
