// The C API from C++: RAII ownership of the handle, the same session.
// Usage: localize_cpp MAP_YAML FRAMES_FILE
#include <cmath>
#include <cstdio>
#include <memory>
#include <stdexcept>
#include <string>

#include "f3loc.h"
#include "frames.h"

namespace {
struct Destroy {
  void operator()(F3locLocalizer *l) const { f3loc_localizer_destroy(l); }
};
using Localizer = std::unique_ptr<F3locLocalizer, Destroy>;

Localizer create(const char *map) {
  F3locLocalizer *raw = nullptr;
  if (f3loc_localizer_create(map, nullptr, &raw) != F3LOC_STATUS_OK)
    throw std::runtime_error(std::string("f3loc: ") + f3loc_last_error());
  return Localizer(raw);
}
}  // namespace

int main(int argc, char **argv) {
  if (argc < 3) return 1;
  TestFrames frames;
  if (read_frames(argv[2], &frames) != 0) return 1;
  int within = 0;
  {
    Localizer loc = create(argv[1]);
    for (uint32_t i = 0; i < frames.count; i++) {
      const TestFrame &fr = frames.frames[i];
      F3locImage img{};
      img.data = fr.rgb;
      img.data_len = size_t(frames.width) * frames.height * 3;
      img.width = frames.width;
      img.height = frames.height;
      img.stride = size_t(frames.width) * 3;
      img.format = F3LOC_PIXEL_FORMAT_RGB8;
      F3locIntrinsics k{frames.fx, frames.fy, frames.cx, frames.cy};
      F3locVioDelta d{};
      for (int j = 0; j < 3; j++) d.translation[j] = fr.translation[j];
      for (int j = 0; j < 4; j++) d.rotation[j] = fr.rotation[j];
      F3locEstimate est{};
      if (f3loc_localizer_push_frame(loc.get(), fr.t, &img, &k, fr.gravity, &d, &est) != F3LOC_STATUS_OK) {
        std::fprintf(stderr, "frame %u: %s\n", i, f3loc_localizer_last_error(loc.get()));
        return 1;
      }
      if (i + 10 >= frames.count && !std::isnan(fr.truth[0]))
        within += std::hypot(est.x - fr.truth[0], est.y - fr.truth[1]) <= 1.0;
    }
  }
  free_frames(&frames);
  std::printf("C++: %d of the last 10 frames within 1 m\n", within);
  return within == 10 ? 0 : 2;
}
