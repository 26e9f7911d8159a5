#include "replay/admission.h"

namespace polyak::replay {

void Admission::park_insert(PendingInsert insert) {
  pending_bytes_ += insert.message->size_bytes();
  pending_inserts_.push_back(std::move(insert));
}

void Admission::park_sample(PendingSample sample) { pending_samples_.push_back(std::move(sample)); }

void Admission::redirect(uint32_t actor, uint64_t sequence, const zmq::message_t& identity) {
  for (auto& p : pending_inserts_) {
    if (p.actor == actor && p.sequence == sequence) p.identity.rebuild(identity.data(), identity.size());
  }
}

}  // namespace polyak::replay
