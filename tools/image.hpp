// A small RGB image for the render job: pixels, PNG output, a colour scale with its legend.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <glm/vec3.hpp>

namespace clbvh::tools {

class Image {
 public:
  Image(int width, int height);
  int width() const { return width_; }
  int height() const { return height_; }
  /// Sets a pixel from linear [0, 1] colour (gamma-encoded on write). Out-of-range x, y ignored.
  void set(int x, int y, glm::vec3 color);
  /// Writes an 8-bit sRGB-ish PNG; throws clbvh::Error when the file cannot be written.
  void write_png(const std::string& path) const;

 private:
  int width_, height_;
  std::vector<std::uint8_t> rgb_;
};

/// A perceptual colour scale from dark blue (0) through green and yellow to red (1).
glm::vec3 heat_color(float t);

/// Draws a horizontal colour bar with labelled ticks from `lo` to `hi` and a caption along the
/// bottom of the image.
void draw_legend(Image& image, double lo, double hi, const std::string& caption);

}  // namespace clbvh::tools
