#include "learner/metrics_log.h"

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <iterator>

#include "common/atomic_file.h"

namespace polyak::learner {
namespace {

// A logged value: its column in the CSV file (nullptr: TensorBoard only) and its
// TensorBoard tag (nullptr: CSV only). `loss`: a curve point only when the interval had
// updates (metrics.csv then writes 0).
template <typename Row>
struct Column {
  const char* csv;
  const char* tag;
  double Row::*value;
  bool loss = false;
  bool needs_temperature = false;  // a curve only of algorithms with a temperature (SAC)
};

using T = TrainingMetrics;
constexpr Column<T> kTraining[] = {
    {"wall_s", nullptr, &T::wall_s},
    {"env_steps", nullptr, &T::env_steps},
    {"updates", "train/updates", &T::updates},
    {"updates_per_s", "perf/updates_per_s", &T::updates_per_s},
    {"env_steps_per_s", "perf/env_steps_per_s", &T::env_steps_per_s},
    {"critic_loss", "train/critic_loss", &T::critic_loss, true},
    {"actor_loss", "train/actor_loss", &T::actor_loss, true},
    {"q_mean", "train/q_mean", &T::q_mean, true},
    {"replay_size", "replay/size", &T::replay_size},
    {"sample_wait_frac", "perf/sample_wait_frac", &T::sample_wait_frac},
    {"policy_version", "policy/version", &T::policy_version},
    {nullptr, "replay/insert_rate", &T::insert_rate},  // one transition per env step
    {nullptr, "replay/sample_rate", &T::sample_rate},
    {nullptr, "security/refused_clients", &T::refused_clients},
    {nullptr, "train/temperature", &T::temperature, true, true},
    {nullptr, "train/entropy", &T::entropy, true, true},
};

using E = EvaluationMetrics;
constexpr Column<E> kEvaluation[] = {
    {"env_steps", nullptr, &E::env_steps},
    {"updates", nullptr, &E::updates},
    {"wall_s", nullptr, &E::wall_s},
    {"policy_version", nullptr, &E::policy_version},
    {"return_mean", "eval/return_mean", &E::return_mean},
    {"return_std", "eval/return_std", &E::return_std},
    {"episodes", nullptr, &E::episodes},
};

// The per-actor curve actor/<id>/blocked_s is named at run time (MetricsLog::episode).
using P = EpisodeMetrics;
constexpr Column<P> kEpisode[] = {
    {"env_steps", nullptr, &P::actor_env_steps},
    {"return", "episode/return", &P::episode_return},
    {"length", "episode/length", &P::length},
    {"policy_version", nullptr, &P::policy_version},
    {"wall_s", nullptr, &P::wall_s},
    {nullptr, "episode/policy_lag", &P::policy_lag},
};

template <typename Row, size_t N>
std::vector<std::string> csv_columns(const Column<Row> (&table)[N], std::vector<std::string> first = {}) {
  for (const auto& c : table) {
    if (c.csv) first.emplace_back(c.csv);
  }
  return first;
}

template <typename Row, size_t N>
void write_csv(CsvWriter& csv, const Column<Row> (&table)[N], const Row& row, std::vector<double> first = {}) {
  for (const auto& c : table) {
    if (c.csv) first.push_back(row.*c.value);
  }
  csv.row(first);
}

template <typename Row, size_t N>
void keep_rows_up_to(const std::string& path, const Column<Row> (&table)[N], double updates) {
  if (!std::filesystem::exists(path)) return;
  const auto columns = csv_columns(table);
  const size_t at = size_t(std::find(columns.begin(), columns.end(), "updates") - columns.begin());
  const std::string text = read_file(path);
  std::string kept;
  bool header = true;
  for (size_t begin = 0; begin < text.size();) {
    size_t end = text.find('\n', begin);
    if (end == std::string::npos) end = text.size();
    const std::string line = text.substr(begin, end - begin);
    begin = end + 1;
    if (line.empty()) continue;
    const auto cells = split_csv_line(line);
    if (header || (at < cells.size() && std::strtod(cells[at].c_str(), nullptr) <= updates)) kept += line + "\n";
    header = false;
  }
  write_file_atomically(path, kept);
}

}  // namespace

void truncate_after_updates(const std::string& run_dir, uint64_t updates) {
  keep_rows_up_to(run_dir + "/eval.csv", kEvaluation, double(updates));
  keep_rows_up_to(run_dir + "/metrics.csv", kTraining, double(updates));
}

std::vector<std::string> training_columns() { return csv_columns(kTraining); }
std::vector<std::string> evaluation_columns() { return csv_columns(kEvaluation); }
std::vector<std::string> episode_columns() { return csv_columns(kEpisode, {"actor"}); }

std::vector<std::string> logged_tags() {
  std::vector<std::string> tags;
  auto add = [&](const auto& table) {
    for (const auto& c : table) {
      if (c.tag) tags.emplace_back(c.tag);
    }
  };
  add(kTraining);
  add(kEvaluation);
  add(kEpisode);
  tags.emplace_back("actor/<i>/blocked_s");
  return tags;
}

MetricsLog::MetricsLog(const std::string& run_dir, bool resume, bool tensorboard, int actors, double start_unix_s)
    : metrics_csv_(run_dir + "/metrics.csv", csv_columns(kTraining), resume),
      eval_csv_(run_dir + "/eval.csv", csv_columns(kEvaluation), resume),
      episodes_csv_(run_dir + "/episodes.csv", episode_columns(), resume),
      start_unix_s_(start_unix_s) {
  // A resumed learner starts a new events file beside the old ones: TensorBoard reads them all.
  if (tensorboard) tb_.emplace(run_dir + "/tb", start_unix_s);
  for (int a = 0; a < actors; ++a) blocked_tags_.push_back("actor/" + std::to_string(a) + "/blocked_s");
}

void MetricsLog::curve(const std::string& tag, double env_steps, double value, double wall_s) {
  if (tb_) tb_->scalar(tag, int64_t(env_steps), float(value), start_unix_s_ + wall_s);
}

void MetricsLog::training(const TrainingMetrics& m) {
  write_csv(metrics_csv_, kTraining, m);
  for (const auto& c : kTraining) {
    if (c.tag && (m.has_losses || !c.loss) && (m.has_temperature || !c.needs_temperature)) {
      curve(c.tag, m.env_steps, m.*c.value, m.wall_s);
    }
  }
  if (tb_) tb_->flush();  // a live TensorBoard sees the rows metrics.csv has
}

void MetricsLog::evaluation(const EvaluationMetrics& m) {
  write_csv(eval_csv_, kEvaluation, m);
  for (const auto& c : kEvaluation) {
    if (c.tag) curve(c.tag, m.env_steps, m.*c.value, m.wall_s);
  }
  if (tb_) tb_->flush();
}

void MetricsLog::episode(const EpisodeMetrics& m) {
  write_csv(episodes_csv_, kEpisode, m, {double(m.actor)});
  // Against the run's env steps when the report arrived: an actor's own steps would make
  // the curves of several actors interleave.
  for (const auto& c : kEpisode) {
    if (c.tag) curve(c.tag, m.run_env_steps, m.*c.value, m.wall_s);
  }
  if (m.actor < blocked_tags_.size()) curve(blocked_tags_[m.actor], m.run_env_steps, m.blocked_s, m.wall_s);
}

}  // namespace polyak::learner
