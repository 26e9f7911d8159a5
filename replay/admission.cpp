#include "replay/admission.h"

namespace polyak::replay {
namespace {

std::string_view bytes_of(const zmq::message_t& identity) {
  return {static_cast<const char*>(identity.data()), identity.size()};
}

}  // namespace

void Admission::park_insert(PendingInsert insert) {
  pending_bytes_ += insert.message->size_bytes();
  pending_inserts_.push_back(std::move(insert));
}

Admission::SampleRefusal Admission::sample_refusal(const zmq::message_t& identity) const {
  const auto it = samples_of_peer_.find(bytes_of(identity));
  if (it != samples_of_peer_.end() && it->second >= sample_bounds_.per_peer) return SampleRefusal::kPeer;
  if (pending_samples_.size() >= sample_bounds_.total) return SampleRefusal::kTotal;
  return SampleRefusal::kNone;
}

void Admission::park_sample(PendingSample sample) {
  const std::string_view peer = bytes_of(sample.identity);
  auto it = samples_of_peer_.find(peer);
  if (it == samples_of_peer_.end()) {
    // Peers with none parked stay in the map, so the learner's requests allocate nothing;
    // they are swept when many have come and gone (a flood from many identities).
    if (samples_of_peer_.size() >= 2 * size_t(sample_bounds_.total)) {
      std::erase_if(samples_of_peer_, [](const auto& entry) { return entry.second == 0; });
    }
    it = samples_of_peer_.emplace(std::string(peer), 0).first;
  }
  if (it->second++ == 0) ++sample_peers_;
  pending_samples_.push_back(std::move(sample));
}

void Admission::forget_sample(const PendingSample& sample) {
  const auto it = samples_of_peer_.find(bytes_of(sample.identity));
  if (it != samples_of_peer_.end() && --it->second == 0) --sample_peers_;
}

void Admission::redirect(uint32_t actor, uint64_t sequence, const zmq::message_t& identity) {
  for (auto& p : pending_inserts_) {
    if (p.actor == actor && p.sequence == sequence) p.identity.rebuild(identity.data(), identity.size());
  }
}

}  // namespace polyak::replay
