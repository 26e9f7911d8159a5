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

BatchShift::BatchShift(nn::ImageShape shape, int pad, int max_batch, uint64_t seed)
    : shape_(shape), pad_(pad), rng_(seed), obs_(shape.size(), max_batch), next_obs_(shape.size(), max_batch) {
  if (shape.height < 2 || shape.width < 2 || pad < 1) {
    throw std::invalid_argument("random shift: needs image observations and a pad >= 1, got " + std::to_string(shape.height) +
                                " x " + std::to_string(shape.width) + " x " + std::to_string(shape.channels) + " and pad " +
                                std::to_string(pad));
  }
}

void BatchShift::apply(replay::Batch& batch) {
  if (batch.obs.rows() != obs_.rows() || batch.obs.cols() != obs_.cols() || batch.next_obs.cols() != obs_.cols()) {
    throw std::invalid_argument("random shift: a batch of " + std::to_string(batch.obs.rows()) + " x " +
                                std::to_string(batch.obs.cols()) + " observations, sized for " + std::to_string(obs_.rows()) +
                                " x " + std::to_string(obs_.cols()));
  }
  random_shift(batch.obs, shape_, pad_, rng_, obs_);
  random_shift(batch.next_obs, shape_, pad_, rng_, next_obs_);
  batch.obs.swap(obs_);
  batch.next_obs.swap(next_obs_);
}

}  // namespace polyak::learner
