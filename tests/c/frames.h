/* Reads the raw frame file tests/it/c_api.rs writes from a recording (so the C
 * programs need no JSON or JPEG decoder):
 *   "F3LF" u32 count u32 width u32 height f64 fx fy cx cy
 *   per frame: f64 t, gravity[3], translation[3], rotation[4], truth[3]
 *              (x, y, yaw; NaN when unknown), then width*height*3 RGB bytes. */
#ifndef F3LOC_TEST_FRAMES_H
#define F3LOC_TEST_FRAMES_H
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
  double t, gravity[3], translation[3], rotation[4], truth[3];
  uint8_t *rgb;
} TestFrame;

typedef struct {
  uint32_t count, width, height;
  double fx, fy, cx, cy;
  TestFrame *frames;
} TestFrames;

static int read_frames(const char *path, TestFrames *out) {
  FILE *f = fopen(path, "rb");
  char magic[4];
  uint32_t i;
  if (!f) return -1;
  if (fread(magic, 1, 4, f) != 4 || memcmp(magic, "F3LF", 4) != 0 ||
      fread(&out->count, 4, 1, f) != 1 || fread(&out->width, 4, 1, f) != 1 ||
      fread(&out->height, 4, 1, f) != 1 || fread(&out->fx, 8, 1, f) != 1 ||
      fread(&out->fy, 8, 1, f) != 1 || fread(&out->cx, 8, 1, f) != 1 ||
      fread(&out->cy, 8, 1, f) != 1) {
    fclose(f);
    return -2;
  }
  out->frames = (TestFrame *)calloc(out->count, sizeof(TestFrame));
  for (i = 0; i < out->count; i++) {
    TestFrame *fr = &out->frames[i];
    size_t n = (size_t)out->width * out->height * 3;
    if (fread(&fr->t, 8, 1, f) != 1 || fread(fr->gravity, 8, 3, f) != 3 ||
        fread(fr->translation, 8, 3, f) != 3 || fread(fr->rotation, 8, 4, f) != 4 ||
        fread(fr->truth, 8, 3, f) != 3) {
      fclose(f);
      return -3;
    }
    fr->rgb = (uint8_t *)malloc(n);
    if (fread(fr->rgb, 1, n, f) != n) {
      fclose(f);
      return -4;
    }
  }
  fclose(f);
  return 0;
}

static void free_frames(TestFrames *t) {
  uint32_t i;
  for (i = 0; i < t->count; i++) free(t->frames[i].rgb);
  free(t->frames);
}
#endif
