package org.f3loc;

import java.nio.ByteBuffer;

/**
 * Camera frames straight from {@code android.media.Image} / CameraX {@code ImageProxy}
 * planes into the localizer, without copying them (the planes' direct ByteBuffers are
 * read in place by native code).
 *
 * <p>A handle comes from {@code FloorplanLocalizer.cameraHandle()} (shares the Kotlin
 * object: its listener hears about these frames) or from {@link #create}; give it back
 * with {@link #release}. Using a handle after releasing it is undefined behaviour.
 *
 * <p>Units and frames: timestamps in seconds; intrinsics {fx, fy, cx, cy} in pixels of
 * the image; gravity {x, y, z} in the camera frame of the image (x right, y down, z
 * forward; any magnitude, e.g. from {@code Sensor.TYPE_GRAVITY} rotated into the camera
 * frame); motion {tx, ty, tz, qx, qy, qz, qw}: the pose of this frame's camera in the
 * previous frame's camera (ARCore's {@code Camera.getPose()} of the previous frame,
 * inverted, composed with this one's), metres.
 *
 * <p>Each push returns {@code double[12]}: frame, timestamp, x, y (metres, floorplan
 * frame), yaw (radians, counter-clockwise from +x), horizontal accuracy (m), heading
 * accuracy (rad), state (0 initializing, 1 localizing, 2 tracking, 3 lost), modes,
 * reason, keyframe (0/1), fused (0/1: the keyframe's depth fused mono and multi-view). Bad input throws {@link IllegalArgumentException} and leaves
 * the localizer unchanged; other failures throw {@link IllegalStateException}.
 *
 * <p>The class loads its native libraries when first used: {@code libonnxruntime.so}
 * when the app ships it (the localizer then finds it by that name, inside the APK
 * too), and {@code libf3loc.so}.
 */
public final class CameraPath {
  private CameraPath() {}

  static {
    try {
      System.loadLibrary("onnxruntime");
    } catch (UnsatisfiedLinkError e) {
      // Not shipped (a localizer of scans only), or named in the settings instead.
    }
    System.loadLibrary("f3loc");
  }

  /** Index of each value in the returned estimate array. */
  public static final int FRAME = 0, TIMESTAMP = 1, X = 2, Y = 3, YAW = 4, ACCURACY = 5,
      HEADING_ACCURACY = 6, STATE = 7, MODES = 8, REASON = 9, KEYFRAME = 10,
      FUSED = 11;

  /** A standalone localizer for a map_server YAML; {@code modelPath} may be null. */
  public static native long create(String mapYaml, String modelPath, int threads);

  /** Gives a handle back; 0 is ignored. */
  public static native void release(long handle);

  /**
   * A {@code YUV_420_888} image as {@code Image.getPlanes()} gives it: the Y plane and
   * its row stride, the U and V planes with their (shared) row and pixel strides.
   */
  public static native double[] pushYuv420(long handle, double timestampS, ByteBuffer y,
      int yRowStride, ByteBuffer u, ByteBuffer v, int uvRowStride, int uvPixelStride,
      int width, int height, double[] intrinsics, double[] gravity, double[] motion);

  /**
   * {@link #pushYuv420} with the depth image the same camera took with it, read in place:
   * ARCore's {@code Frame.acquireDepthImage16Bits()} ({@code DEPTH16}: 16-bit millimetres
   * in the platform's byte order, 0 for no measurement), its plane's buffer and row stride
   * in bytes, its size, and the camera's intrinsics scaled to it ({@code depthIntrinsics}
   * {fx, fy, cx, cy} in depth pixels) and its timestamp ({@code Image.getTimestamp()} in
   * seconds: within 0.1 s of the photograph's, else refused). It is taken in the
   * photograph's gravity. Per ray the filter takes the depth sensor's where it sees a wall,
   * each weighing two of the network's (the settings' {@code depth.fusedWeight}), the
   * network's elsewhere (beyond its reach, outside its view). {@code cameraHeightM}: the
   * camera's height above the floor in metres when the app knows it (the detected floor
   * plane), {@code Double.NaN} to find it from the floor in view. Bad input throws
   * {@link IllegalArgumentException} naming what was refused ({@code depth} for the image's
   * size, stride, timestamp or a buffer that is not direct, {@code camera} for its
   * intrinsics, {@code camera_height_m}) and changes nothing.
   */
  public static native double[] pushYuv420WithDepth(long handle, double timestampS,
      ByteBuffer y, int yRowStride, ByteBuffer u, ByteBuffer v, int uvRowStride,
      int uvPixelStride, int width, int height, double[] intrinsics, double[] gravity,
      double[] motion, ByteBuffer depth, int depthRowStride, int depthWidth, int depthHeight,
      double[] depthIntrinsics, double depthTimestampS, double cameraHeightM);

  /**
   * {@link #pushYuv420WithDepth} with ARCore's raw depth and its confidence, both read in
   * place: {@code Frame.acquireRawDepthImage16Bits()} ({@code DEPTH16}) as {@code depth},
   * and {@code Frame.acquireRawDepthConfidenceImage()} ({@code Y8}: one byte a pixel, 0 to
   * 255, the depth image's size) as {@code confidence} with its plane's row stride in
   * bytes; a pixel whose confidence is below {@code minConfidence} (0 to 255; 0 keeps
   * every pixel) holds no measurement. Refusals as {@link #pushYuv420WithDepth}; a
   * confidence plane that cannot hold the depth image, a heap buffer or a minimum outside
   * 0 to 255 throw {@link IllegalArgumentException} naming {@code depth.confidence}.
   */
  public static native double[] pushYuv420WithRawDepth(long handle, double timestampS,
      ByteBuffer y, int yRowStride, ByteBuffer u, ByteBuffer v, int uvRowStride,
      int uvPixelStride, int width, int height, double[] intrinsics, double[] gravity,
      double[] motion, ByteBuffer depth, int depthRowStride, int depthWidth, int depthHeight,
      ByteBuffer confidence, int confidenceRowStride, int minConfidence,
      double[] depthIntrinsics, double depthTimestampS, double cameraHeightM);

  /** An RGBA image in a direct ByteBuffer with its row stride in bytes. */
  public static native double[] pushRgba(long handle, double timestampS, ByteBuffer rgba,
      int rowStride, int width, int height, double[] intrinsics, double[] gravity,
      double[] motion);
}
