#include "tools/image.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "clbvh/clbvh.hpp"

#define STB_IMAGE_WRITE_IMPLEMENTATION
#include <stb_image_write.h>
#include <stb_easy_font.h>

namespace clbvh::tools {
namespace {

std::uint8_t encode(float linear) {
  const float c = std::clamp(linear, 0.0f, 1.0f);
  return static_cast<std::uint8_t>(std::lround(255.0f * std::pow(c, 1.0f / 2.2f)));
}

// Text with stb_easy_font: it emits axis-aligned quads, filled here pixel by pixel.
void draw_text(Image& image, int x, int y, const std::string& text, glm::vec3 color, int scale) {
  alignas(float) static char buffer[99999];
  std::string copy = text;
  const int quads = stb_easy_font_print(0, 0, copy.data(), nullptr, buffer, sizeof buffer);
  const float* v = reinterpret_cast<const float*>(buffer);
  for (int q = 0; q < quads; ++q) {
    const float* quad = v + q * 16;  // 4 vertices of (x, y, z, rgba-as-float)
    const float x0 = std::min(quad[0], quad[8]), x1 = std::max(quad[0], quad[8]);
    const float y0 = std::min(quad[1], quad[9]), y1 = std::max(quad[1], quad[9]);
    const auto s = static_cast<float>(scale);
    for (int py = static_cast<int>(y0 * s); py < static_cast<int>(y1 * s); ++py) {
      for (int px = static_cast<int>(x0 * s); px < static_cast<int>(x1 * s); ++px) {
        image.set(x + px, y + py, color);
      }
    }
  }
}

int text_width(const std::string& text, int scale) {
  std::string copy = text;
  return stb_easy_font_width(copy.data()) * scale;
}

}  // namespace

Image::Image(int width, int height)
    : width_(width), height_(height), rgb_(static_cast<std::size_t>(width) * height * 3, 0) {}

void Image::set(int x, int y, glm::vec3 color) {
  if (x < 0 || y < 0 || x >= width_ || y >= height_) return;
  const std::size_t i = (static_cast<std::size_t>(y) * width_ + x) * 3;
  rgb_[i] = encode(color.r);
  rgb_[i + 1] = encode(color.g);
  rgb_[i + 2] = encode(color.b);
}

void Image::write_png(const std::string& path) const {
  if (!stbi_write_png(path.c_str(), width_, height_, 3, rgb_.data(), width_ * 3)) {
    throw Error("cannot write the image " + path);
  }
}

glm::vec3 heat_color(float t) {
  // Piecewise-linear through blue, cyan, green, yellow, red (linear-light values).
  static const glm::vec3 stops[] = {{0.01f, 0.02f, 0.25f}, {0.0f, 0.35f, 0.8f},
                                    {0.05f, 0.7f, 0.2f},   {0.95f, 0.85f, 0.05f},
                                    {0.85f, 0.05f, 0.02f}};
  const float s = std::clamp(t, 0.0f, 1.0f) * 4.0f;
  const int i = std::min(3, static_cast<int>(s));
  const float f = s - static_cast<float>(i);
  return stops[i] * (1.0f - f) + stops[i + 1] * f;
}

void draw_legend(Image& image, double lo, double hi, const std::string& caption) {
  const int scale = std::max(1, image.width() / 400);
  const int bar_h = 10 * scale, margin = 8 * scale;
  const int bar_w = image.width() / 2;
  const int x0 = (image.width() - bar_w) / 2;
  const int y0 = image.height() - bar_h - 2 * margin - 8 * scale;
  // A dark panel behind the legend keeps it readable on any image.
  for (int y = y0 - margin; y < image.height(); ++y) {
    for (int x = x0 - 3 * margin; x < x0 + bar_w + 3 * margin; ++x) {
      image.set(x, y, glm::vec3(0.0f));
    }
  }
  for (int x = 0; x < bar_w; ++x) {
    const glm::vec3 c = heat_color(static_cast<float>(x) / static_cast<float>(bar_w - 1));
    for (int y = 0; y < bar_h; ++y) image.set(x0 + x, y0 + y, c);
  }
  const glm::vec3 white(1.0f);
  for (int k = 0; k <= 4; ++k) {
    const double value = lo + (hi - lo) * k / 4.0;
    char label[32];
    std::snprintf(label, sizeof label, "%.0f", value);
    const int tx = x0 + bar_w * k / 4;
    for (int y = 0; y < 3 * scale; ++y) image.set(tx, y0 + bar_h + y, white);
    draw_text(image, tx - text_width(label, scale) / 2, y0 + bar_h + 4 * scale, label, white,
              scale);
  }
  draw_text(image, x0 - 3 * margin + margin, y0 - margin + scale, caption, white, scale);
}

}  // namespace clbvh::tools
