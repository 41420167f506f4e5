package org.f3loc.sample

import android.app.Activity
import android.os.Bundle
import android.util.Log
import com.google.ar.core.Frame
import com.google.ar.core.Pose
import com.google.ar.core.Session
import org.f3loc.CameraPath
import uniffi.f3loc.FloorplanLocalizer
import uniffi.f3loc.LocalizationReason
import uniffi.f3loc.LocalizationState
import uniffi.f3loc.LocalizerListener
import uniffi.f3loc.LocationEstimate
import uniffi.f3loc.defaultSettings
import java.io.File

/**
 * Feeds ARCore frames to f3loc: the CPU camera image (YUV_420_888 planes, no copy),
 * gravity in the camera frame, and the motion since the previous frame from
 * ARCore's camera pose. Rendering and permission handling are left out.
 */
class MainActivity : Activity() {
    private lateinit var session: Session
    private lateinit var localizer: FloorplanLocalizer
    private var handle = 0L
    private var previous: Pose? = null

    override fun onCreate(savedInstanceState: Bundle?) {
        super.onCreate(savedInstanceState)
        session = Session(this)
        val dir = filesDir
        for (name in listOf("mono.json", "mono.onnx", "floor.yaml", "floor.png")) {
            val f = File(dir, name)
            if (!f.exists()) assets.open(name).use { i -> f.outputStream().use { i.copyTo(it) } }
        }
        localizer = FloorplanLocalizer(
            File(dir, "floor.yaml").path,
            defaultSettings().copy(modelPath = File(dir, "mono.json").path),
        )
        localizer.setListener(object : LocalizerListener {
            override fun onEstimate(estimate: LocationEstimate) {
                Log.i("f3loc", "x ${estimate.x} y ${estimate.y} ±${estimate.horizontalAccuracyM} m")
            }
            override fun onStateChanged(state: LocalizationState, reason: LocalizationReason, hint: String) {
                Log.i("f3loc", "$state: $hint")
            }
        })
        handle = localizer.cameraHandle().toLong()
    }

    /** Call once per ARCore frame (from the GL thread's onDrawFrame). */
    fun onFrame(frame: Frame) {
        val pose = frame.camera.pose
        val image = try { frame.acquireCameraImage() } catch (e: Exception) { return }
        image.use { img ->
            val intr = frame.camera.imageIntrinsics
            val f = intr.focalLength
            val c = intr.principalPoint
            // ARCore's CPU image is in sensor orientation; its camera frame is the
            // image's (x right, y down, z forward) up to that rotation.
            val gWorld = floatArrayOf(0f, -9.81f, 0f)
            val gCam = pose.inverse().rotateVector(gWorld) // GL camera axes (x right, y up, -z forward)
            val gravity = doubleArrayOf(gCam[0].toDouble(), -gCam[1].toDouble(), -gCam[2].toDouble())
            val prev = previous ?: pose
            val delta = prev.inverse().compose(pose)
            val t = delta.translation
            val q = delta.rotationQuaternion
            val motion = doubleArrayOf(t[0].toDouble(), t[1].toDouble(), t[2].toDouble(),
                q[0].toDouble(), q[1].toDouble(), q[2].toDouble(), q[3].toDouble())
            previous = pose
            val planes = img.planes
            try {
                CameraPath.pushYuv420(handle, frame.timestamp * 1e-9,
                    planes[0].buffer, planes[0].rowStride,
                    planes[1].buffer, planes[2].buffer, planes[1].rowStride, planes[1].pixelStride,
                    img.width, img.height,
                    doubleArrayOf(f[0].toDouble(), f[1].toDouble(), c[0].toDouble(), c[1].toDouble()),
                    gravity, motion)
            } catch (e: IllegalArgumentException) {
                Log.w("f3loc", "frame refused: ${e.message}")
            }
        }
    }

    override fun onDestroy() {
        CameraPath.release(handle)
        localizer.close()
        session.close()
        super.onDestroy()
    }
}
