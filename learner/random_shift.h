// DrQ's image augmentation on a sampled batch (Kostrikov, Yarats and Fergus 2020, "Image
// Augmentation Is All You Need", section 3.1; DrQ-v2's RandomShiftsAug): every image is
// padded by `pad` pixels on each side, repeating its border pixels (ReplicationPad2d), and a
// crop of the original size is taken at a uniformly random offset, i.e. each image moves by
// (dy, dx), each uniform in [-pad, pad], the pixels entering from outside repeating the
// border. DrQ-v2 takes the crop by grid_sample at whole-pixel offsets, which is this same
// shift. Each image of the batch draws its own offset; the channels of an image (a frame
// stack) move together.
//
// Images are channels-last columns (common/nn/conv2d.h): (height x width x channels values
// x batch), column-major. Allocates nothing.
#pragma once

#include <Eigen/Core>

#include <cstdint>

#include "common/nn/conv2d.h"
#include "common/rng.h"
#include "replay/transition.h"

namespace polyak::learner {

// out = every column of `in` shifted as above. `in` and `out` are (shape.size() x batch) and
// must not overlap; pad >= 0 (0 copies). Throws std::invalid_argument on shapes that do not
// match or pad < 0.
void random_shift(const Eigen::Ref<const Eigen::MatrixXf>& in, const nn::ImageShape& shape, int pad, Rng& rng,
                  Eigen::Ref<Eigen::MatrixXf> out);

// The random shift of a run (learner.random_shift) on the batches it samples: both
// observations of every transition, each by an offset of its own (DrQ and DrQ-v2 augment s
// and s' independently: `obs = aug(obs); next_obs = aug(next_obs)`). Allocates only in the
// constructor.
class BatchShift {
 public:
  // Throws std::invalid_argument unless `shape` is an image (height and width above 1) and
  // pad >= 1.
  BatchShift(nn::ImageShape shape, int pad, int max_batch, uint64_t seed);
  // Replaces batch.obs and batch.next_obs by their shifted images (buffers swapped, nothing
  // allocated).
  void apply(replay::Batch& batch);

 private:
  nn::ImageShape shape_;
  int pad_;
  Rng rng_;
  Eigen::MatrixXf obs_, next_obs_;
};

}  // namespace polyak::learner
