import java.io.BufferedInputStream;
import java.io.DataInputStream;
import java.io.FileInputStream;
import java.io.IOException;
import java.nio.ByteBuffer;
import java.nio.ByteOrder;
import org.f3loc.CameraPath;

/**
 * Pushes a recording of photographs (NV21, Android-style planes as in LocalizeJni) and
 * their depth images (DEPTH16 planes: millimetres in the platform's byte order, rows
 * padded to a stride wider than the image, as Android's Image planes are) through
 * CameraPath.pushYuv420WithDepth, and prints every estimate's x, y and yaw as the bits
 * of their doubles ("E frame x y yaw keyframe") for the test to compare with the Rust
 * API. One frame's depth plane starts at an odd address (read through the copy path);
 * before frame 3 four bad depth images (a heap buffer, an odd stride, too few rows, half
 * a second old) are pushed and must be refused naming depth. From frame 20 on the frames go
 * through CameraPath.pushYuv420WithRawDepth with a Y8 confidence plane (rows padded to
 * width + 16 bytes; confidence (7 r + 3 c) mod 256, minimum 64), before frame 21 three bad
 * planes (too short, a heap buffer, a minimum of 256) must be refused naming depth.confidence.
 * Usage: java -cp ... LocalizeJniDepth MAP_YAML FRAMES
 */
public class LocalizeJniDepth {
  static double readD(DataInputStream in) throws IOException {
    return Double.longBitsToDouble(Long.reverseBytes(in.readLong()));
  }

  static int readI(DataInputStream in) throws IOException {
    return Integer.reverseBytes(in.readInt());
  }

  static ByteBuffer direct(byte[] b) {
    ByteBuffer d = ByteBuffer.allocateDirect(b.length);
    d.put(b).flip();
    return d;
  }

  public static void main(String[] args) throws Exception {
    DataInputStream in = new DataInputStream(new BufferedInputStream(new FileInputStream(args[1])));
    byte[] magic = new byte[4];
    in.readFully(magic);
    int count = readI(in), w = readI(in), h = readI(in);
    double[] k = {readD(in), readD(in), readD(in), readD(in)};
    int dw = readI(in), dh = readI(in);
    double[] dk = {readD(in), readD(in), readD(in), readD(in)};
    int stride = dw * 2 + 64;
    long loc = CameraPath.create(args[0], null, 1);
    int refused = 0;
    for (int i = 0; i < count; i++) {
      double t = readD(in);
      double[] g = {readD(in), readD(in), readD(in)};
      double[] m = new double[7];
      for (int j = 0; j < 7; j++) m[j] = readD(in);
      byte[] yb = new byte[w * h];
      in.readFully(yb);
      ByteBuffer y = direct(yb);
      byte[] vu = new byte[w * h / 2];
      in.readFully(vu);
      ByteBuffer all = direct(vu);
      ByteBuffer v = all.duplicate();
      v.limit(vu.length - 1);
      v = v.slice();
      ByteBuffer u = all.duplicate();
      u.position(1);
      u = u.slice();
      // The depth plane: rows of `stride` bytes, the last one unpadded.
      int shift = i == 5 ? 1 : 0;
      ByteBuffer backing = ByteBuffer.allocateDirect(shift + (dh - 1) * stride + dw * 2);
      backing.position(shift);
      ByteBuffer depth = backing.slice().order(ByteOrder.nativeOrder());
      for (int r = 0; r < dh; r++) {
        for (int c = 0; c < dw; c++) {
          depth.putShort(r * stride + 2 * c, Short.reverseBytes(in.readShort()));
        }
      }
      if (i == 3) {
        ByteBuffer[] bad = {ByteBuffer.allocate(depth.capacity()), depth, depth, depth};
        int[] strides = {stride, stride + 1, stride, stride};
        int[] heights = {dh, dh, dh + 1, dh};
        double[] times = {t, t, t, t - 0.5};
        for (int b = 0; b < bad.length; b++) {
          try {
            CameraPath.pushYuv420WithDepth(loc, t, y, w, u, v, w, 2, w, h, k, g, m,
                bad[b], strides[b], dw, heights[b], dk, times[b], Double.NaN);
          } catch (IllegalArgumentException e) {
            if (e.getMessage().contains("depth")) refused++;
            System.out.println("refused as expected: " + e.getMessage());
          }
        }
      }
      double[] e;
      if (i < 20) {
        e = CameraPath.pushYuv420WithDepth(loc, t, y, w, u, v, w, 2, w, h, k, g, m,
            depth, stride, dw, dh, dk, t, Double.NaN);
      } else {
        int cs = dw + 16;
        ByteBuffer conf = ByteBuffer.allocateDirect((dh - 1) * cs + dw);
        for (int r = 0; r < dh; r++) {
          for (int c = 0; c < dw; c++) conf.put(r * cs + c, (byte) ((7 * r + 3 * c) % 256));
        }
        if (i == 21) {
          ByteBuffer[] bad = {ByteBuffer.allocateDirect(conf.capacity() - 1),
              ByteBuffer.allocate(conf.capacity()), conf};
          int[] mins = {64, 64, 256};
          for (int b = 0; b < bad.length; b++) {
            try {
              CameraPath.pushYuv420WithRawDepth(loc, t, y, w, u, v, w, 2, w, h, k, g, m,
                  depth, stride, dw, dh, bad[b], cs, mins[b], dk, t, Double.NaN);
            } catch (IllegalArgumentException x) {
              if (x.getMessage().contains("depth.confidence")) refused++;
              System.out.println("refused as expected: " + x.getMessage());
            }
          }
        }
        e = CameraPath.pushYuv420WithRawDepth(loc, t, y, w, u, v, w, 2, w, h, k, g, m,
            depth, stride, dw, dh, conf, cs, 64, dk, t, Double.NaN);
      }
      System.out.printf("E %d %x %x %x %d%n", i, Double.doubleToRawLongBits(e[CameraPath.X]),
          Double.doubleToRawLongBits(e[CameraPath.Y]), Double.doubleToRawLongBits(e[CameraPath.YAW]),
          (long) e[CameraPath.KEYFRAME]);
    }
    CameraPath.release(loc);
    System.exit(refused == 7 ? 0 : 2);
  }
}
