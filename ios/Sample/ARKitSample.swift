// A minimal ARKit sample: each ARFrame's camera image, gravity and the camera's
// motion since the previous frame go to f3loc; its estimate is the place on
// the floorplan. Not compiled in this repository (no Swift toolchain there).
import ARKit
import F3loc
import simd

final class FloorplanSession: NSObject, ARSessionDelegate, LocalizerListener {
    private let localizer: FloorplanLocalizer
    private var previous: simd_float4x4?

    init(mapYaml: String) throws {
        var settings = defaultSettings()
        settings.modelPath = Bundle.module.path(forResource: "mono", ofType: "json")
        localizer = try FloorplanLocalizer(mapYaml: mapYaml, settings: settings)
        super.init()
        localizer.setListener(listener: self)
    }

    func session(_ session: ARSession, didUpdate frame: ARFrame) {
        let buffer = frame.capturedImage // 420YpCbCr8BiPlanarFullRange (NV12)
        CVPixelBufferLockBaseAddress(buffer, .readOnly)
        defer { CVPixelBufferUnlockBaseAddress(buffer, .readOnly) }
        let w = CVPixelBufferGetWidthOfPlane(buffer, 0), h = CVPixelBufferGetHeightOfPlane(buffer, 0)
        let yStride = CVPixelBufferGetBytesPerRowOfPlane(buffer, 0)
        let uvStride = CVPixelBufferGetBytesPerRowOfPlane(buffer, 1)
        // One contiguous NV12 buffer (the Swift binding takes bytes; a zero-copy
        // C entry point is f3loc_localizer_push_frame in f3loc.h).
        var data = Data(count: yStride * h + uvStride * h / 2)
        data.withUnsafeMutableBytes { dst in
            memcpy(dst.baseAddress!, CVPixelBufferGetBaseAddressOfPlane(buffer, 0)!, yStride * h)
            memcpy(dst.baseAddress! + yStride * h, CVPixelBufferGetBaseAddressOfPlane(buffer, 1)!, uvStride * h / 2)
        }
        let k = frame.camera.intrinsics
        let image = CameraImage(data: data, width: UInt32(w), height: UInt32(h), stride: UInt32(yStride),
                                format: .nv12, fx: Double(k[0][0]), fy: Double(k[1][1]),
                                cx: Double(k[2][0]), cy: Double(k[2][1]))
        // Gravity in the camera's image frame (x right, y down, z forward).
        let t = frame.camera.transform
        let down = simd_float4(0, -9.81, 0, 0)
        let g = simd_mul(t.inverse, down) // ARKit camera axes: x right, y up, -z forward
        let prev = previous ?? t
        let delta = simd_mul(prev.inverse, t)
        previous = t
        let q = simd_quatf(delta)
        let motion = TrackerMotion(tx: Double(delta.columns.3.x), ty: Double(delta.columns.3.y),
                                   tz: Double(delta.columns.3.z), qx: Double(q.imag.x), qy: Double(q.imag.y),
                                   qz: Double(q.imag.z), qw: Double(q.real))
        _ = try? localizer.pushFrame(timestampS: frame.timestamp, image: image,
                                     gravityX: Double(g.x), gravityY: Double(-g.y), gravityZ: Double(-g.z),
                                     motion: motion)
    }

    func onEstimate(estimate: LocationEstimate) {
        print("x \(estimate.x) y \(estimate.y) ±\(estimate.horizontalAccuracyM) m")
    }

    func onStateChanged(state: LocalizationState, reason: LocalizationReason, hint: String) {
        print("\(state): \(hint)")
    }
}
