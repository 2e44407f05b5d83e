// PNG line charts (OpenCV) for verify --plot: labelled axes, optional log10 y scale.
#pragma once

#include <string>
#include <vector>

namespace loopvla {

struct Series {
  std::string name;
  std::vector<double> values;  // one per x label; values <= 0 are drawn at the floor of a log axis
};

void write_line_chart(const std::string& path, const std::string& title, const std::string& x_label, const std::string& y_label,
                      const std::vector<std::string>& x_ticks, const std::vector<Series>& series, bool log_y);

}  // namespace loopvla
