#include "deploy/progress_feed.h"

#include "common/csv.h"

namespace polyak::deploy {

std::vector<std::string> Tail::new_lines() {
  std::vector<std::string> out;
  std::ifstream in(path_);
  if (!in) return out;
  in.seekg(offset_);
  std::string line;
  while (std::getline(in, line)) {
    if (in.eof()) break;  // a partial line: read it next time
    offset_ += std::streamoff(line.size() + 1);
    out.push_back(line);
  }
  return out;
}

ProgressFeed::ProgressFeed(Progress& progress, std::string eval_csv, std::string metrics_csv, std::string episodes_csv)
    : progress_(progress), eval_(std::move(eval_csv)), metrics_(std::move(metrics_csv)), episodes_(std::move(episodes_csv)) {}

void ProgressFeed::update(double now_s) {
  if (now_s - last_update_ <= 0.2) return;
  for (const auto& line : metrics_.new_lines()) progress_.metrics_row(line);
  const auto episodes = episodes_.new_lines();
  if (!episodes.empty()) progress_.episode_row(episodes.back());
  print_new_evals();
  progress_.tick(now_s);
  last_update_ = now_s;
}

void ProgressFeed::print_new_evals() {
  for (const auto& line : eval_.new_lines()) {
    const auto f = split_csv_line(line);
    if (f.size() >= 7 && f[0] != "env_steps") {
      progress_.eval_row(line);
      progress_.line("eval  env_steps " + f[0] + "  updates " + f[1] + "  return " + f[4] + " ± " + f[5] + "  (" + f[6] +
                     " episodes, " + f[2] + " s)");
    }
  }
}

}  // namespace polyak::deploy
