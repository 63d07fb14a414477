// The reports of eval-sparse (sparse_eval.h): its JSON and its console table.
#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <sstream>
#include <string>

#include "m3vs/eval/sparse_eval.h"

namespace m3vs::eval {

nlohmann::json ToJson(const SparseEvalResult& r) {
  nlohmann::json j;
  auto num = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(); };
  j["observations"] = r.observations;
  j["evaluated"] = r.evaluated;
  j["median_depth"] = num(r.median_depth);
  j["rejected"] = {{"unknown_view", r.rejects.unknown_view},
                   {"outside_image", r.rejects.outside_image},
                   {"no_depth_map", r.rejects.no_depth_map},
                   {"outside_depth_map", r.rejects.outside_depth_map},
                   {"first_problem", r.rejects.first_problem}};
  nlohmann::json rows = nlohmann::json::array();
  for (const auto& row : r.depth) {
    rows.push_back({{"confidence", row.confidence},
                    {"covered", row.covered},
                    {"coverage", row.coverage},
                    {"median_rel", num(row.median_rel)},
                    {"within_pct", row.within_pct},
                    {"within_intervals", row.within_int}});
  }
  j["depth"] = rows;
  if (r.fused) {
    const auto& f = *r.fused;
    j["fused"] = {{"kept", f.covered},
                  {"kept_share", f.coverage},
                  {"median_rel", num(f.median_rel)},
                  {"within_pct", f.within_pct},
                  {"within_intervals", f.within_int}};
  }
  if (r.cloud_points >= 0) {
    nlohmann::json c = {{"points", r.cloud_points}, {"sparse_points", r.sparse_points}};
    nlohmann::json within = nlohmann::json::array();
    for (size_t k = 0; k < r.tau.size(); ++k) {
      within.push_back({{"tau", r.tau[k]}, {"share", r.within_tau[k]}});
    }
    c["within_tau"] = within;
    j["cloud"] = c;
  }
  return j;
}

std::string SparseTable(const SparseEvalResult& r) {
  std::ostringstream os;
  char line[256];
  std::snprintf(line,
                sizeof(line),
                "sparse points: %lld observations, %lld scored, median depth %.4g\n",
                static_cast<long long>(r.observations),
                static_cast<long long>(r.evaluated),
                r.median_depth);
  os << line;
  if (!r.depth.empty()) {
    os << "  conf >   coverage  median rel   <=0.5%    <=1%    <=2%    <=5%   <=1int  <=2int  "
          "<=4int\n";
    for (const auto& row : r.depth) {
      std::snprintf(line,
                    sizeof(line),
                    "  %6.2f   %7.1f%%  %9.3f%%",
                    row.confidence,
                    100 * row.coverage,
                    100 * row.median_rel);
      os << line;
      for (double v : row.within_pct) {
        std::snprintf(line, sizeof(line), " %6.1f%%", 100 * v);
        os << line;
      }
      for (double v : row.within_int) {
        std::snprintf(line, sizeof(line), " %6.1f%%", 100 * v);
        os << line;
      }
      os << "\n";
    }
  }
  if (r.fused) {
    std::snprintf(line,
                  sizeof(line),
                  "  fused: %.1f%% of the observations kept, median rel %.3f%%",
                  100 * r.fused->coverage,
                  100 * r.fused->median_rel);
    os << line;
    for (double v : r.fused->within_pct) {
      std::snprintf(line, sizeof(line), " %6.1f%%", 100 * v);
      os << line;
    }
    os << "\n";
  }
  if (r.cloud_points >= 0) {
    std::snprintf(line,
                  sizeof(line),
                  "  cloud: %lld points; of %lld sparse points",
                  static_cast<long long>(r.cloud_points),
                  static_cast<long long>(r.sparse_points));
    os << line;
    for (size_t k = 0; k < r.tau.size(); ++k) {
      std::snprintf(line, sizeof(line), ", %.1f%% within %.4g", 100 * r.within_tau[k], r.tau[k]);
      os << line;
    }
    os << "\n";
  }
  if (r.rejects.unknown_view + r.rejects.outside_image + r.rejects.outside_depth_map > 0) {
    os << "  NOT SCORED: " << r.rejects.unknown_view << " of unknown views, "
       << r.rejects.outside_image << " outside their image, " << r.rejects.outside_depth_map
       << " outside their depth map; first: " << r.rejects.first_problem << "\n";
  }
  return os.str();
}

}  // namespace m3vs::eval
