/* Localizes a recorded session through the C API (include/f3loc.h) and checks
 * the error paths. Usage: localize MAP_YAML FRAMES_FILE [CREATE_DESTROY_LOOPS]
 * Exit status 0 when the last 10 frames are within 1 m of the ground truth. */
#define _DEFAULT_SOURCE /* mkdtemp, opendir under -std=c99 */
#include <dirent.h>
#include <math.h>
#include <unistd.h>
#include <stdio.h>
#include <string.h>

#include "f3loc.h"
#include "frames.h"

#define CHECK(cond, ...)                   \
  do {                                     \
    if (!(cond)) {                         \
      fprintf(stderr, "FAILED: " __VA_ARGS__); \
      fprintf(stderr, "\n");               \
      return 1;                            \
    }                                      \
  } while (0)

/* The F3locImage of a recorded frame's RGB8 pixels. */
static F3locImage frame_image(const TestFrames *frames, const TestFrame *fr) {
  F3locImage img;
  memset(&img, 0, sizeof img);
  img.data = fr->rgb;
  img.data_len = (size_t)frames->width * frames->height * 3;
  img.width = frames->width;
  img.height = frames->height;
  img.stride = (size_t)frames->width * 3;
  img.format = F3LOC_PIXEL_FORMAT_RGB8;
  return img;
}

/* The library's log lines, counted (the callback may run on any thread). */
/* A 64 x 48 depth image of metres (a wall 2 m ahead fills the view when
 * they are all 2), packed, no confidence plane. */
static F3locDepthImage wall_depth(const float *metres) {
  F3locDepthImage d;
  memset(&d, 0, sizeof d);
  d.data = metres;
  d.data_len = 64 * 48 * sizeof(float);
  d.width = 64;
  d.height = 48;
  d.stride = 64 * sizeof(float);
  d.format = F3LOC_DEPTH_FORMAT_METRES_F32;
  return d;
}

static volatile int log_lines = 0;
static void on_log(uint32_t level, const char *target, const char *message, void *user) {
  (void)user;
  if (level >= 1 && level <= 5 && target && message && strlen(message) > 0) log_lines++;
  if (log_lines == 1) printf("log (%u, %s): %s\n", level, target, message);
}

/* The whole file at `path` (NUL-terminated; its length in *len), or NULL. */
static char *read_file(const char *path, size_t *len) {
  FILE *f = fopen(path, "rb");
  if (!f) return NULL;
  fseek(f, 0, SEEK_END);
  long n = ftell(f);
  fseek(f, 0, SEEK_SET);
  char *buf = malloc((size_t)n + 1);
  if (buf && fread(buf, 1, (size_t)n, f) != (size_t)n) {
    free(buf);
    buf = NULL;
  }
  fclose(f);
  if (buf) buf[n] = 0;
  if (len) *len = (size_t)n;
  return buf;
}

/* The value of `key:` in a flat YAML (static storage), or "". */
static const char *yaml_value(const char *yaml, const char *key) {
  static char value[256];
  const char *p = yaml ? strstr(yaml, key) : NULL;
  size_t n = 0;
  value[0] = 0;
  if (!p) return value;
  p += strlen(key);
  while (*p == ':' || *p == ' ') p++;
  while (p[n] && p[n] != '\n' && p[n] != '\r' && n + 1 < sizeof value) n++;
  memcpy(value, p, n);
  value[n] = 0;
  return value;
}

/* `name` beside the file `path` (malloc'd). */
static char *sibling(const char *path, const char *name) {
  const char *slash = strrchr(path, '/');
  size_t dir = slash ? (size_t)(slash - path + 1) : 0;
  char *out = malloc(dir + strlen(name) + 1);
  memcpy(out, path, dir);
  strcpy(out + dir, name);
  return out;
}

/* world_from_cur = world_from_prev * prev_from_cur, with the tracker's
 * delta (translation, quaternion x y z w). */
static void compose(F3locTrackerPose *p, const double t[3], const double q[4]) {
  const double *a = p->rotation;
  double r[4], v[3], tv[3];
  /* Rotate t by a: v = a t a*. */
  tv[0] = 2 * (a[1] * t[2] - a[2] * t[1]);
  tv[1] = 2 * (a[2] * t[0] - a[0] * t[2]);
  tv[2] = 2 * (a[0] * t[1] - a[1] * t[0]);
  v[0] = t[0] + a[3] * tv[0] + (a[1] * tv[2] - a[2] * tv[1]);
  v[1] = t[1] + a[3] * tv[1] + (a[2] * tv[0] - a[0] * tv[2]);
  v[2] = t[2] + a[3] * tv[2] + (a[0] * tv[1] - a[1] * tv[0]);
  r[0] = a[3] * q[0] + a[0] * q[3] + a[1] * q[2] - a[2] * q[1];
  r[1] = a[3] * q[1] - a[0] * q[2] + a[1] * q[3] + a[2] * q[0];
  r[2] = a[3] * q[2] + a[0] * q[1] - a[1] * q[0] + a[2] * q[3];
  r[3] = a[3] * q[3] - a[0] * q[0] - a[1] * q[1] - a[2] * q[2];
  for (int j = 0; j < 3; j++) p->position[j] += v[j];
  memcpy(p->rotation, r, sizeof r);
}

/* What the DESDF progress callback saw (called from worker threads, so the
 * counters are updated atomically). */
struct progress_seen {
  int calls;
  uint64_t done_max;
  uint64_t total;
};

static void on_progress(uint64_t done, uint64_t total, void *user) {
  struct progress_seen *p = (struct progress_seen *)user;
  __atomic_fetch_add(&p->calls, 1, __ATOMIC_RELAXED);
  __atomic_store_n(&p->total, total, __ATOMIC_RELAXED);
  uint64_t cur = __atomic_load_n(&p->done_max, __ATOMIC_RELAXED);
  while (done > cur && !__atomic_compare_exchange_n(&p->done_max, &cur, done, 0, __ATOMIC_RELAXED, __ATOMIC_RELAXED)) {
  }
}

/* Removes the files in `dir`, then `dir`. */
static void remove_dir(const char *dir) {
  char path[512];
  DIR *d = opendir(dir);
  struct dirent *e;
  while (d && (e = readdir(d)) != NULL) {
    if (e->d_name[0] == '.')
      continue;
    snprintf(path, sizeof path, "%s/%s", dir, e->d_name);
    unlink(path);
  }
  if (d)
    closedir(d);
  rmdir(dir);
}

int main(int argc, char **argv) {
  TestFrames frames;
  F3locLocalizer *loc = NULL, *alone = NULL, *at = NULL, *mem = NULL;
  char *yaml_text = NULL, *image_path = NULL;
  F3locBytes png = {NULL, 0}, none = {NULL, 0};
  F3locRecorder *recorder = NULL;
  const char *record_dir = getenv("F3LOC_RECORD_DIR");
  F3locTrackerPose pose = {{0, 0, 0}, {0, 0, 0, 1}};
  F3locTrackerFromMap tfm;
  F3locConfig config, bad_config;
  F3locEstimate est;
  F3locLargeFloorState large;
  F3locStatus s;
  uint32_t i, within = 0, fused = 0, early_fused = 0, alone_fused = 0, differ = 0;
  int loops = argc > 3 ? atoi(argv[3]) : 0;
  CHECK(argc >= 3, "usage: localize MAP_YAML FRAMES_FILE [LOOPS [DESDF_CACHE]]");
  CHECK(read_frames(argv[2], &frames) == 0, "cannot read %s", argv[2]);
  printf("f3loc %s, %u frames of %u x %u\n", f3loc_version(), frames.count, frames.width, frames.height);

  f3loc_set_log_callback(on_log, NULL, 3);
  /* Creation errors come back with a message and a NULL handle. */
  s = f3loc_localizer_create("/nonexistent/map.yaml", NULL, &loc);
  CHECK(s == F3LOC_STATUS_IO && loc == NULL, "missing map gave %d", (int)s);
  CHECK(strlen(f3loc_last_error()) > 0, "no message for a missing map");
  CHECK(f3loc_localizer_create(argv[1], NULL, NULL) == F3LOC_STATUS_NULL_POINTER, "NULL out");

  /* Create and destroy repeatedly (leak check under valgrind/ASan). */
  for (i = 0; i < (uint32_t)loops; i++) {
    CHECK(f3loc_localizer_create(argv[1], NULL, &loc) == F3LOC_STATUS_OK, "create: %s", f3loc_last_error());
    f3loc_localizer_destroy(loc);
    loc = NULL;
  }

  CHECK(f3loc_config_default(&config, sizeof config) == F3LOC_STATUS_OK, "config");
  CHECK(config.struct_size == sizeof config, "struct_size");
  CHECK(strncmp(f3loc_status_string(F3LOC_STATUS_IO), "F3LOC_STATUS_IO", 15) == 0, "status string");
  CHECK(config.door_model == F3LOC_DOOR_MODEL_BEST_OF, "door model %u", config.door_model);
  config.threads = 1;
  /* The multi-view path is off by default; the test turns it on with the
   * checkout's models (the harness names them in F3LOC_MODEL_DIR). */
  CHECK(config.multi_view_path == NULL, "multi-view on by default");
  config.multi_view_path = getenv("F3LOC_MODEL_DIR");
  CHECK(config.multi_view_path != NULL, "F3LOC_MODEL_DIR is not set");
  /* With a cache file the first localizer below writes the DESDF there and
   * the others read it back instead of casting it again. */
  if (argc > 4)
    config.desdf_cache_path = argv[4];
  CHECK(config.motion_noise.trans_floor_m > 0.0 && config.multi_view.fuse == 1, "defaults");
  /* A negative motion noise is refused. */
  bad_config = config;
  bad_config.motion_noise.alpha3 = -0.1;
  s = f3loc_localizer_create(argv[1], &bad_config, &loc);
  CHECK(s == F3LOC_STATUS_INVALID_ARGUMENT && loc == NULL, "negative noise gave %d", (int)s);
  CHECK(strstr(f3loc_last_error(), "noise") != NULL, "message: %s", f3loc_last_error());
  s = f3loc_localizer_create(argv[1], &config, &loc);
  CHECK(s == F3LOC_STATUS_OK && loc != NULL, "create: %s", f3loc_last_error());
  /* A twin that takes the multi-view depth alone (no fusion), fed the first
   * frames: the same estimates until the multi-view model first runs. */
  bad_config = config;
  bad_config.multi_view.fuse = 0;
  s = f3loc_localizer_create(argv[1], &bad_config, &alone);
  CHECK(s == F3LOC_STATUS_OK && alone != NULL, "create: %s", f3loc_last_error());
  CHECK(f3loc_localizer_estimate(loc, &est) == F3LOC_STATUS_INVALID_ARGUMENT, "estimate before any frame");
  /* Large floors go coarse to fine by default; this small one is dense. */
  CHECK(config.large_floor_enabled == 1 && config.large_floor.coarse_cell_m == 0.5 &&
            config.large_floor.window_m == 40.0,
        "large-floor defaults");
  /* λ follows the rays' fit by default, from 5 m. */
  CHECK(config.lambda_m == 5.0 && config.adaptive_lambda_enabled == 1 && config.adaptive_lambda.per_misfit == 10.0 &&
            config.adaptive_lambda.min_m == 5.0 && config.adaptive_lambda.max_m == 30.0 &&
            config.adaptive_lambda.smoothing == 0.2,
        "likelihood λ defaults");
  memset(&large, 0xff, sizeof large);
  CHECK(f3loc_localizer_large_floor(loc, &large) == F3LOC_STATUS_OK && !large.coarse_to_fine && !large.fine &&
            large.windows == 0,
        "large floor state of a small floor");
  CHECK(f3loc_localizer_large_floor(loc, NULL) == F3LOC_STATUS_NULL_POINTER, "large floor NULL out");
  if (record_dir) {
    /* Record the first 20 frames as an app would, for f3loc replay. */
    F3locIntrinsics rk = {frames.fx, frames.fy, frames.cx, frames.cy};
    s = f3loc_recorder_create(record_dir, &rk, frames.width, frames.height, 0, &recorder);
    CHECK(s == F3LOC_STATUS_OK && recorder != NULL, "recorder: %s", f3loc_last_error());
  }
  /* A twin fed absolute tracker poses (the deltas composed from the first
   * camera's frame) with the IMU's gravity: the same estimates. */
  s = f3loc_localizer_create(argv[1], &config, &at);
  CHECK(s == F3LOC_STATUS_OK && at != NULL, "create: %s", f3loc_last_error());
  /* A twin whose floorplan comes from memory, as from an app's assets. */
  yaml_text = read_file(argv[1], NULL);
  image_path = sibling(argv[1], yaml_value(yaml_text, "image"));
  png.data = (const uint8_t *)read_file(image_path, &png.len);
  CHECK(yaml_text != NULL && png.data != NULL, "cannot read %s", image_path);
  F3locBytes dangling = {NULL, 5};
  CHECK(f3loc_localizer_create_from_memory(yaml_text, dangling, none, &config, NULL, none, &mem) == F3LOC_STATUS_NULL_POINTER &&
            mem == NULL,
        "NULL image bytes");
  F3locBytes junk = {(const uint8_t *)"junk", 4};
  s = f3loc_localizer_create_from_memory(yaml_text, junk, none, &config, NULL, none, &mem);
  CHECK(s == F3LOC_STATUS_MAP && mem == NULL, "junk image gave %d: %s", (int)s, f3loc_last_error());
  s = f3loc_localizer_create_from_memory(yaml_text, png, none, &config, NULL, none, &mem);
  CHECK(s == F3LOC_STATUS_OK && mem != NULL, "create from memory: %s", f3loc_last_error());

  for (i = 0; i < frames.count; i++) {
    const TestFrame *fr = &frames.frames[i];
    F3locImage img = frame_image(&frames, fr);
    F3locIntrinsics k = {frames.fx, frames.fy, frames.cx, frames.cy};
    F3locVioDelta d;
    memcpy(d.translation, fr->translation, sizeof d.translation);
    memcpy(d.rotation, fr->rotation, sizeof d.rotation);

    if (i == 5) {
      /* Bad input is refused with a message and changes nothing. */
      double nan_g[3] = {NAN, 9.8, 0.0};
      F3locImage bad = img;
      bad.stride -= 1;
      CHECK(f3loc_localizer_push_frame(loc, fr->t, &img, &k, nan_g, &d, &est) == F3LOC_STATUS_INVALID_ARGUMENT, "NaN gravity");
      CHECK(strstr(f3loc_localizer_last_error(loc), "gravity") != NULL, "message: %s", f3loc_localizer_last_error(loc));
      CHECK(f3loc_localizer_push_frame(loc, fr->t, &bad, &k, fr->gravity, &d, &est) == F3LOC_STATUS_INVALID_ARGUMENT, "bad stride");
      CHECK(f3loc_localizer_push_frame(NULL, fr->t, &img, &k, fr->gravity, &d, &est) == F3LOC_STATUS_NULL_POINTER, "NULL handle");
      CHECK(f3loc_localizer_push_frame(loc, fr->t, NULL, &k, fr->gravity, &d, &est) == F3LOC_STATUS_NULL_POINTER, "NULL image");
    }
    s = f3loc_localizer_push_frame(loc, fr->t, &img, &k, fr->gravity, &d, &est);
    CHECK(s == F3LOC_STATUS_OK, "frame %u: %s", i, f3loc_localizer_last_error(loc));
    if (i + 10 >= frames.count && !isnan(fr->truth[0])) {
      double e = hypot(est.x - fr->truth[0], est.y - fr->truth[1]);
      within += e <= 1.0;
    }
    CHECK(!est.fused || est.keyframe, "frame %u: fused but not a keyframe", i);
    fused += est.fused;
    if (i < 20) {
      F3locEstimate e3;
      if (i > 0)
        compose(&pose, fr->translation, fr->rotation);
      s = f3loc_localizer_push_frame(mem, fr->t, &img, &k, fr->gravity, &d, &e3);
      CHECK(s == F3LOC_STATUS_OK && e3.x == est.x && e3.y == est.y, "frame %u: the floorplan from memory differs", i);
      if (recorder)
        CHECK(f3loc_recorder_push(recorder, fr->t, &img, fr->gravity, &pose) == F3LOC_STATUS_OK, "record: %s",
              f3loc_last_error());
      s = f3loc_localizer_push_frame_at(at, fr->t, &img, &k, &pose, fr->gravity, &e3, &tfm);
      CHECK(s == F3LOC_STATUS_OK, "frame %u at a pose: %s", i, f3loc_localizer_last_error(at));
      CHECK(fabs(e3.x - est.x) < 1e-6 && fabs(e3.y - est.y) < 1e-6 && e3.state == est.state,
            "frame %u: absolute poses gave (%.3f, %.3f), deltas (%.3f, %.3f)", i, e3.x, e3.y, est.x, est.y);
      if (i == 19) {
        double w[3], xy[2];
        CHECK(f3loc_tracker_from_map_to_tracker(&tfm, 1.5, 2.5, 0.0, w) == F3LOC_STATUS_OK, "to tracker");
        CHECK(f3loc_tracker_from_map_to_map(&tfm, w, xy) == F3LOC_STATUS_OK, "to map");
        CHECK(fabs(xy[0] - 1.5) < 1e-9 && fabs(xy[1] - 2.5) < 1e-9, "round trip (%.3f, %.3f)", xy[0], xy[1]);
        CHECK(f3loc_tracker_from_map_to_map(&tfm, NULL, xy) == F3LOC_STATUS_NULL_POINTER, "NULL world");
        pose.rotation[3] = NAN;
        s = f3loc_localizer_push_frame_at(at, fr->t + 1.0, &img, &k, &pose, NULL, &e3, NULL);
        CHECK(s == F3LOC_STATUS_INVALID_ARGUMENT && strstr(f3loc_localizer_last_error(at), "world_from_camera"),
              "NaN pose: %d %s", (int)s, f3loc_localizer_last_error(at));
      }
    }
    if (i < 40) {
      F3locEstimate e2;
      s = f3loc_localizer_push_frame(alone, fr->t, &img, &k, fr->gravity, &d, &e2);
      CHECK(s == F3LOC_STATUS_OK, "frame %u: %s", i, f3loc_localizer_last_error(alone));
      CHECK(e2.fused == est.fused, "frame %u: the multi-view model ran in one twin only", i);
      early_fused += est.fused;
      alone_fused += e2.fused;
      if (early_fused == 0)
        CHECK(e2.x == est.x && e2.y == est.y && e2.yaw == est.yaw, "frame %u: twins differ before the multi-view model ran", i);
      else
        differ += e2.x != est.x || e2.y != est.y || e2.yaw != est.yaw;
    }
    if (est.keyframe && i % 20 == 0)
      printf("frame %3u: x %.2f y %.2f yaw %.2f +-%.2f m state %d %s\n", i, est.x, est.y, est.yaw,
             est.horizontal_accuracy_m, (int)est.state, f3loc_reason_hint(est.reason));
  }
  CHECK(f3loc_localizer_estimate(loc, &est) == F3LOC_STATUS_OK, "estimate");
  printf("final: x %.2f y %.2f, state %d; %u of the last 10 frames within 1 m; %u fused keyframes\n", est.x, est.y,
         (int)est.state, within, fused);
  CHECK(fused > 0, "the bundled models never fused mono and multi-view");
  CHECK(early_fused > 0 && alone_fused == early_fused && differ > 0,
        "multi_view.fuse = 0: %u multi-view keyframes, %u with fusion, %u estimates differ", alone_fused, early_fused, differ);
  CHECK(log_lines > 0, "no log line reached the callback");
  f3loc_set_log_callback(NULL, NULL, 0);
  f3loc_localizer_destroy(alone);
  f3loc_localizer_destroy(at);
  f3loc_localizer_destroy(mem);
  CHECK(f3loc_recorder_finish(recorder) == F3LOC_STATUS_OK, "finish: %s", f3loc_last_error());
  free(yaml_text);
  free(image_path);
  free((void *)png.data);
  CHECK(f3loc_localizer_reset(loc) == F3LOC_STATUS_OK, "reset");
  /* A depth sensor's scan instead of a frame: 11 rays, left to right. */
  float rays[12] = {2, 2.1f, 2.3f, 2.6f, 3, 3.2f, 3, 2.6f, 2.3f, 2.1f, 2, 9};
  CHECK(f3loc_localizer_push_rays(loc, 100.0, rays, 12, 0, 0, 0, &est) == F3LOC_STATUS_INVALID_ARGUMENT, "12 rays");
  CHECK(strstr(f3loc_localizer_last_error(loc), "rays") != NULL, "message: %s", f3loc_localizer_last_error(loc));
  CHECK(f3loc_localizer_push_rays(loc, 100.0, NULL, 11, 0, 0, 0, &est) == F3LOC_STATUS_NULL_POINTER, "NULL rays");
  s = f3loc_localizer_push_rays(loc, 100.0, rays, 11, 0, 0, 0, &est);
  CHECK(s == F3LOC_STATUS_OK && est.keyframe, "scan: %s", f3loc_localizer_last_error(loc));
  s = f3loc_localizer_push_rays(loc, 100.5, rays, 11, 0.3, 0, 0.1, &est);
  CHECK(s == F3LOC_STATUS_OK && est.keyframe, "second scan: %s", f3loc_localizer_last_error(loc));
  /* A sensor narrower than the fan: its centred 7 rays. */
  s = f3loc_localizer_push_rays(loc, 101.0, rays + 2, 7, 0.3, 0, 0, &est);
  CHECK(s == F3LOC_STATUS_OK && est.keyframe, "7 centred rays: %s", f3loc_localizer_last_error(loc));
  /* A localizer for scans only loads no model (this path does not exist),
   * refuses camera frames and takes scans. */
  {
    F3locLocalizer *scans = NULL;
    F3locImage img = frame_image(&frames, &frames.frames[0]);
    F3locIntrinsics k = {frames.fx, frames.fy, frames.cx, frames.cy};
    F3locVioDelta d = {{0, 0, 0}, {0, 0, 0, 1}};
    bad_config = config;
    bad_config.model_path = "/nonexistent/models";
    bad_config.scans_only = 1;
    s = f3loc_localizer_create(argv[1], &bad_config, &scans);
    CHECK(s == F3LOC_STATUS_OK && scans != NULL, "create for scans: %s", f3loc_last_error());
    s = f3loc_localizer_push_frame(scans, 0.0, &img, &k, frames.frames[0].gravity, &d, &est);
    CHECK(s == F3LOC_STATUS_INVALID_ARGUMENT, "a frame to a scans-only localizer gave %d", (int)s);
    CHECK(strstr(f3loc_localizer_last_error(scans), "scans only") != NULL, "message: %s", f3loc_localizer_last_error(scans));
    s = f3loc_localizer_push_rays(scans, 0.0, rays, 11, 0, 0, 0, &est);
    CHECK(s == F3LOC_STATUS_OK && est.keyframe, "scan: %s", f3loc_localizer_last_error(scans));
    f3loc_localizer_destroy(scans);
  }
  /* A depth image's confidence plane is read: on a fresh localizer of scans
   * only, a minimum above every pixel's level (ARKit's 2: high) leaves
   * nothing observed, the same plane with a minimum of 1 localizes. */
  {
    static float wall[64 * 48];
    static uint8_t high[64 * 48];
    const uint8_t mins[2] = {3, 1};
    F3locIntrinsics dk = {40.0, 40.0, 31.5, 23.5};
    F3locVioDelta still = {{0.0, 0.0, 0.0}, {0.0, 0.0, 0.0, 1.0}};
    const double level_g[3] = {0.0, 9.81, 0.0};
    F3locDepthImage dimg;
    int i;
    for (i = 0; i < 64 * 48; i++) {
      wall[i] = 2.0f;
      high[i] = 2;
    }
    dimg = wall_depth(wall);
    dimg.confidence = high;
    dimg.confidence_len = sizeof high;
    dimg.confidence_stride = 64;
    bad_config = config;
    bad_config.scans_only = 1;
    for (i = 0; i < 2; i++) {
      F3locLocalizer *fresh = NULL;
      s = f3loc_localizer_create(argv[1], &bad_config, &fresh);
      CHECK(s == F3LOC_STATUS_OK, "create for depth: %s", f3loc_last_error());
      dimg.min_confidence = mins[i];
      s = f3loc_localizer_push_depth(fresh, 0.0, &dimg, &dk, level_g, 0.0, &still, &est);
      CHECK(s == F3LOC_STATUS_OK && (est.state == F3LOC_STATE_INITIALIZING) == (mins[i] == 3),
            "confidence minimum %u: status %d, state %d: %s", (unsigned)mins[i], (int)s, (int)est.state,
            f3loc_localizer_last_error(fresh));
      f3loc_localizer_destroy(fresh);
    }
  }
  /* A DESDF cache directory and the build's progress: the first localizer
   * builds (the callback climbs to its total) and writes the cache there, the
   * second loads it (no callback). */
  {
    char dir[] = "/tmp/f3loc-desdf-XXXXXX";
    struct progress_seen seen = {0, 0, 0};
    F3locLocalizer *a = NULL, *b = NULL;
    CHECK(mkdtemp(dir) != NULL, "mkdtemp");
    bad_config = config;
    bad_config.scans_only = 1;
    bad_config.desdf_cache_path = NULL;
    bad_config.desdf_cache_dir = dir;
    bad_config.desdf_progress = on_progress;
    bad_config.desdf_progress_user = &seen;
    s = f3loc_localizer_create(argv[1], &bad_config, &a);
    CHECK(s == F3LOC_STATUS_OK && a != NULL, "create with a cache dir: %s", f3loc_last_error());
    CHECK(seen.calls >= 2 && seen.total > 0 && seen.done_max == seen.total,
          "progress: %d calls, %llu of %llu", seen.calls, (unsigned long long)seen.done_max,
          (unsigned long long)seen.total);
    seen.calls = 0;
    s = f3loc_localizer_create(argv[1], &bad_config, &b);
    CHECK(s == F3LOC_STATUS_OK && b != NULL, "create from the cache dir: %s", f3loc_last_error());
    CHECK(seen.calls == 0, "the cached DESDF was rebuilt (%d progress calls)", seen.calls);
    f3loc_localizer_destroy(a);
    f3loc_localizer_destroy(b);
    remove_dir(dir);
  }
  /* An IMDF venue (F3LOC_TEST_IMDF names the test venue's archive): one
   * floorplan per level, placed on Earth; a localizer on the ground floor
   * maps its points to WGS84 and takes a WGS84 fix there; the demo's plan,
   * which is not placed on Earth, refuses both. */
  if (getenv("F3LOC_TEST_IMDF")) {
    char vdir[] = "/tmp/f3loc-venue-XXXXXX";
    char level0[600];
    uint32_t levels = 0;
    double lat = 0, lon = 0;
    F3locLocalizer *onearth = NULL;
    CHECK(mkdtemp(vdir) != NULL, "mkdtemp");
    s = f3loc_import_imdf(getenv("F3LOC_TEST_IMDF"), vdir, 0.0, &levels);
    CHECK(s == F3LOC_STATUS_OK && levels == 2, "import: %d levels: %s", (int)levels, f3loc_last_error());
    printf("imported %u levels\n", levels);
    snprintf(level0, sizeof level0, "%s/level_0.yaml", vdir);
    bad_config = config;
    bad_config.scans_only = 1;
    bad_config.desdf_cache_path = NULL;
    s = f3loc_localizer_create(level0, &bad_config, &onearth);
    CHECK(s == F3LOC_STATUS_OK, "create on level 0: %s", f3loc_last_error());
    s = f3loc_localizer_to_wgs84(onearth, 0.0, 0.0, &lat, &lon);
    CHECK(s == F3LOC_STATUS_OK && fabs(lat - 47.377) < 0.01 && fabs(lon - 8.542) < 0.01, "to_wgs84: %f %f", lat, lon);
    s = f3loc_localizer_apply_fix_wgs84(onearth, lat, lon, 1.0);
    CHECK(s == F3LOC_STATUS_OK, "fix: %s", f3loc_localizer_last_error(onearth));
    s = f3loc_localizer_to_wgs84(loc, 0.0, 0.0, &lat, &lon);
    CHECK(s == F3LOC_STATUS_INVALID_ARGUMENT, "to_wgs84 without a georeference gave %d", (int)s);
    s = f3loc_localizer_apply_fix_wgs84(loc, 47.0, 8.0, 1.0);
    CHECK(s == F3LOC_STATUS_INVALID_ARGUMENT, "a WGS84 fix without a georeference gave %d", (int)s);
    s = f3loc_import_imdf(argv[1], vdir, 0.0, NULL);
    CHECK(s != F3LOC_STATUS_OK, "a YAML file imported as IMDF");
    f3loc_localizer_destroy(onearth);
    /* The venue localizer over both levels, without an initial level: both
     * are searched; climbing 2 m moves the ground floor's hypothesis to the
     * first floor and drops the first floor's (no level above it), so the
     * first floor is left, and the level changed. */
    {
      char venue_yaml[600];
      F3locVenueLocalizer *vl = NULL;
      F3locVenueLevel lv;
      F3locEstimate ve;
      float flat[11];
      uint32_t count = 0;
      const char *id0, *id1;
      int k;
      for (k = 0; k < 11; k++) flat[k] = 2.0f;
      snprintf(venue_yaml, sizeof venue_yaml, "%s/venue.yaml", vdir);
      s = f3loc_venue_localizer_create(NULL, &bad_config, NULL, &vl);
      CHECK(s == F3LOC_STATUS_NULL_POINTER && vl == NULL, "venue create without a path gave %d", (int)s);
      s = f3loc_venue_localizer_create(venue_yaml, &bad_config, "no-such-level", &vl);
      CHECK(s == F3LOC_STATUS_INVALID_ARGUMENT && strstr(f3loc_last_error(), "initial_level"),
            "an unknown initial level gave %d: %s", (int)s, f3loc_last_error());
      s = f3loc_venue_localizer_create(venue_yaml, &bad_config, NULL, &vl);
      CHECK(s == F3LOC_STATUS_OK && vl != NULL, "venue create: %s", f3loc_last_error());
      CHECK(f3loc_venue_localizer_level_count(vl, &count) == F3LOC_STATUS_OK && count == 2, "%u levels", count);
      id0 = f3loc_venue_localizer_level_id(vl, 0);
      id1 = f3loc_venue_localizer_level_id(vl, 1);
      CHECK(id0 && id1 && strcmp(id0, id1) != 0 && f3loc_venue_localizer_level_id(vl, 2) == NULL, "level ids");
      s = f3loc_venue_localizer_push_rays(vl, 0.0, flat, 11, 0, 0, 0, 0.0, &ve, &lv);
      CHECK(s == F3LOC_STATUS_OK && lv.candidates == 2 && lv.certainty < 1.0,
            "first scan: %d, %u candidates, certainty %f", (int)s, lv.candidates, lv.certainty);
      s = f3loc_venue_localizer_push_rays(vl, 0.5, flat, 4, 0, 0, 0, 0.0, &ve, &lv);
      CHECK(s == F3LOC_STATUS_INVALID_ARGUMENT, "4 rays gave %d", (int)s);
      s = f3loc_venue_localizer_push_rays(vl, 1.0, flat, 11, 0, 0, 0, 2.0, &ve, &lv);
      CHECK(s == F3LOC_STATUS_OK && lv.changed == 1 && lv.ordinal == 1 && lv.candidates == 1 &&
                lv.level_index == 1 && fabs(lv.climb_m + 1.5) < 1e-9,
            "after the climb: %d, ordinal %d, index %u, %u candidates, climb %f", (int)s, lv.ordinal,
            lv.level_index, lv.candidates, lv.climb_m);
      /* A depth image on the venue of scans only: a wall 2 m ahead fills
       * a 64 x 48 depth camera's view. */
      {
        static float metres[64 * 48];
        static uint8_t confidence[64 * 48];
        F3locDepthImage dimg;
        F3locIntrinsics dk = {40.0, 40.0, 31.5, 23.5};
        F3locVioDelta still = {{0.0, 0.0, 0.0}, {0.0, 0.0, 0.0, 1.0}};
        const double level_g[3] = {0.0, 9.81, 0.0};
        int i;
        for (i = 0; i < 64 * 48; i++) metres[i] = 2.0f;
        dimg = wall_depth(metres);
        s = f3loc_venue_localizer_push_depth(vl, 2.0, &dimg, &dk, level_g, 0.0, &still, &ve, &lv);
        CHECK(s == F3LOC_STATUS_OK && lv.ordinal == 1, "venue depth: %d %s", (int)s, f3loc_last_error());
        s = f3loc_venue_localizer_push_depth(vl, 3.0, NULL, &dk, level_g, 0.0, &still, &ve, &lv);
        CHECK(s == F3LOC_STATUS_NULL_POINTER && strstr(f3loc_last_error(), "depth"),
              "venue depth NULL gave %d", (int)s);
        /* With ARKit's confidence levels (2: high), low ones (0) dropped. */
        for (i = 0; i < 64 * 48; i++) confidence[i] = 2;
        dimg.confidence = confidence;
        dimg.confidence_len = sizeof confidence;
        dimg.confidence_stride = 64;
        dimg.min_confidence = 1;
        s = f3loc_venue_localizer_push_depth(vl, 4.0, &dimg, &dk, level_g, 0.0, &still, &ve, &lv);
        CHECK(s == F3LOC_STATUS_OK && lv.ordinal == 1, "venue depth with confidence: %d %s", (int)s,
              f3loc_last_error());
        dimg.confidence_len = 64 * 47;
        s = f3loc_venue_localizer_push_depth(vl, 5.0, &dimg, &dk, level_g, 0.0, &still, &ve, &lv);
        CHECK(s == F3LOC_STATUS_INVALID_ARGUMENT && strstr(f3loc_last_error(), "depth.confidence"),
              "a short confidence plane gave %d", (int)s);
      }
      s = f3loc_venue_localizer_to_wgs84(vl, 0.0, 0.0, &lat, &lon);
      CHECK(s == F3LOC_STATUS_OK && fabs(lat - 47.377) < 0.01, "venue to_wgs84: %f", lat);
      f3loc_venue_localizer_destroy(vl);
      f3loc_venue_localizer_destroy(NULL);
      s = f3loc_venue_localizer_level_count(NULL, &count);
      CHECK(s == F3LOC_STATUS_NULL_POINTER, "level count on NULL gave %d", (int)s);
    }
    remove_dir(vdir);
  }
  f3loc_localizer_destroy(loc);
  f3loc_localizer_destroy(NULL);
  free_frames(&frames);
  return within == 10 ? 0 : 2;
}
