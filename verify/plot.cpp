#include "verify/plot.h"

#include <algorithm>
#include <cmath>

#include <png.h>

#include <opencv2/imgproc.hpp>

#include "runtime/io/atomic_file.h"
#include "runtime/error.h"

namespace loopvla {
namespace {

const cv::Scalar kColors[] = {{200, 80, 30}, {40, 40, 220}, {40, 160, 40}, {160, 40, 160}};
constexpr int kWidth = 1000, kHeight = 640, kLeft = 110, kRight = 200, kTop = 50, kBottom = 200;

// The image (8-bit BGR) as PNG file bytes, through libpng's simplified API.
std::string encode_png(const cv::Mat& bgr, const std::string& path) {
  png_image image{};
  image.version = PNG_IMAGE_VERSION;
  image.width = static_cast<png_uint_32>(bgr.cols);
  image.height = static_cast<png_uint_32>(bgr.rows);
  image.format = PNG_FORMAT_BGR;
  const auto stride = static_cast<png_int_32>(bgr.step);
  png_alloc_size_t size = 0;
  std::string bytes;
  if (png_image_write_to_memory(&image, nullptr, &size, 0, bgr.data, stride, nullptr)) {
    bytes.resize(size);
    if (png_image_write_to_memory(&image, bytes.data(), &size, 0, bgr.data, stride, nullptr)) return bytes.substr(0, size);
  }
  throw InputError(path + ": cannot encode PNG: " + image.message);
}

void text(cv::Mat& img, const std::string& s, cv::Point at, double scale = 0.45, int thickness = 1) {
  cv::putText(img, s, at, cv::FONT_HERSHEY_SIMPLEX, scale, {30, 30, 30}, thickness, cv::LINE_AA);
}

std::string tick_label(double v, bool log_y) {
  char buf[32];
  if (log_y) std::snprintf(buf, sizeof buf, "1e%d", static_cast<int>(std::lround(v)));
  else std::snprintf(buf, sizeof buf, "%.3g", v);
  return buf;
}

}  // namespace

void write_line_chart(const std::string& path, const std::string& title, const std::string& x_label, const std::string& y_label,
                      const std::vector<std::string>& x_ticks, const std::vector<Series>& series, bool log_y) {
  cv::Mat img(kHeight, kWidth, CV_8UC3, cv::Scalar(255, 255, 255));
  const int plot_w = kWidth - kLeft - kRight, plot_h = kHeight - kTop - kBottom;
  // y range over finite values (log axis: positive values; the floor stands for exact zeros).
  double lo = INFINITY, hi = -INFINITY;
  for (const Series& s : series) {
    for (double v : s.values) {
      if (!std::isfinite(v) || (log_y && v <= 0)) continue;
      const double y = log_y ? std::log10(v) : v;
      lo = std::min(lo, y);
      hi = std::max(hi, y);
    }
  }
  if (!std::isfinite(lo)) lo = log_y ? -12 : 0, hi = log_y ? 0 : 1;
  if (log_y) lo = std::floor(lo) - 1, hi = std::ceil(hi);
  if (hi <= lo) hi = lo + 1;
  const size_t n = std::max<size_t>(1, x_ticks.size());
  auto px = [&](size_t i) { return kLeft + static_cast<int>(n == 1 ? plot_w / 2 : static_cast<double>(i) * plot_w / static_cast<double>(n - 1)); };
  auto py = [&](double v) {
    const double y = log_y ? (v > 0 ? std::log10(v) : lo) : v;
    return kTop + plot_h - static_cast<int>((std::clamp(y, lo, hi) - lo) / (hi - lo) * plot_h);
  };
  // Axes, grid and ticks.
  cv::rectangle(img, {kLeft, kTop}, {kLeft + plot_w, kTop + plot_h}, {0, 0, 0}, 1);
  const int y_ticks = log_y ? static_cast<int>(hi - lo) : 5;
  for (int t = 0; t <= y_ticks; ++t) {
    const double y = lo + (hi - lo) * t / y_ticks;
    const int yy = kTop + plot_h - static_cast<int>(plot_h * static_cast<double>(t) / y_ticks);
    cv::line(img, {kLeft, yy}, {kLeft + plot_w, yy}, {225, 225, 225}, 1);
    text(img, tick_label(y, log_y), {kLeft - 60, yy + 5});
  }
  const size_t stride = std::max<size_t>(1, n / 24);
  for (size_t i = 0; i < x_ticks.size(); i += stride) {
    cv::line(img, {px(i), kTop + plot_h}, {px(i), kTop + plot_h + 5}, {0, 0, 0}, 1);
    // Drawn right-aligned, so after the counter-clockwise turn the text starts at the axis.
    cv::Mat label(20, 200, CV_8UC3, cv::Scalar(255, 255, 255));
    int baseline = 0;
    const int width = cv::getTextSize(x_ticks[i], cv::FONT_HERSHEY_SIMPLEX, 0.38, 1, &baseline).width;
    text(label, x_ticks[i], {std::max(0, 198 - width), 14}, 0.38);
    cv::Mat rotated;
    cv::rotate(label, rotated, cv::ROTATE_90_COUNTERCLOCKWISE);
    const int x0 = std::clamp(px(i) - 10, 0, kWidth - rotated.cols);
    const int y0 = kTop + plot_h + 8;
    const cv::Rect roi(x0, y0, rotated.cols, std::min(rotated.rows, kHeight - y0));
    cv::Mat dst = img(roi);
    cv::min(dst, rotated(cv::Rect(0, 0, roi.width, roi.height)), dst);
  }
  text(img, title, {kLeft, 30}, 0.65, 2);
  text(img, x_label, {kLeft + plot_w / 2 - 40, kHeight - 8}, 0.5);
  cv::Mat ylab(24, 320, CV_8UC3, cv::Scalar(255, 255, 255));
  text(ylab, y_label + (log_y ? " (log scale)" : ""), {0, 17}, 0.5);
  cv::Mat yrot;
  cv::rotate(ylab, yrot, cv::ROTATE_90_COUNTERCLOCKWISE);
  const int yh = std::min(yrot.rows, plot_h);
  cv::Mat ydst = img(cv::Rect(8, kTop + (plot_h - yh) / 2, yrot.cols, yh));
  cv::min(ydst, yrot(cv::Rect(0, 0, yrot.cols, yh)), ydst);
  // Series and legend.
  for (size_t s = 0; s < series.size(); ++s) {
    const cv::Scalar color = kColors[s % std::size(kColors)];
    for (size_t i = 0; i < series[s].values.size(); ++i) {
      const cv::Point p(px(i), py(series[s].values[i]));
      cv::circle(img, p, 3, color, cv::FILLED, cv::LINE_AA);
      if (i > 0) cv::line(img, {px(i - 1), py(series[s].values[i - 1])}, p, color, 2, cv::LINE_AA);
    }
    const int ly = kTop + 20 + 22 * static_cast<int>(s);
    cv::line(img, {kLeft + plot_w + 15, ly - 4}, {kLeft + plot_w + 40, ly - 4}, color, 2);
    text(img, series[s].name, {kLeft + plot_w + 45, ly});
  }
  if (log_y) text(img, "exact zeros at the bottom edge", {kLeft + plot_w + 15, kTop + plot_h}, 0.35);
  write_text_file(path, encode_png(img, path));
}

}  // namespace loopvla
