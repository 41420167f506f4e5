// A minimal ARKit sample: each ARFrame's camera image and the camera's
// absolute pose go to f3loc (it derives the motion and gravity); its estimate
// is the place on the floorplan, with the transform between ARKit's world and
// the plan. `recording` records the session for QA (`f3loc replay` reads it).
// Not compiled in this repository (no Swift toolchain there).
import ARKit
import F3loc
import simd

final class FloorplanSession: NSObject, ARSessionDelegate, LocalizerListener {
    private let localizer: FloorplanLocalizer
    private var recorder: SessionRecorder?

    /// Builds the localizer (call it off the main thread: the first open of a
    /// large plan builds its DESDF for seconds; `progress` hears how far).
    init(mapYaml: String, progress: DesdfProgressListener? = nil) throws {
        var settings = defaultSettings()
        settings.modelPath = Bundle.module.path(forResource: "mono", ofType: "json")
        settings.desdfCacheDir = FileManager.default.urls(for: .cachesDirectory, in: .userDomainMask)
            .first?.appendingPathComponent("f3loc").path
        settings.desdfProgress = progress
        // An iPhone's LiDAR reaches about 5 m.
        settings.depth.maxRangeM = 5.0
        localizer = try FloorplanLocalizer(mapYaml: mapYaml, settings: settings)
        super.init()
        localizer.setListener(listener: ListenerOnQueue(self, queue: .main))
    }

    /// Starts or stops recording into `dir` (for QA).
    func recording(_ on: Bool, dir: URL, frame: ARFrame) throws {
        try recorder?.finish()
        recorder = nil
        if on {
            let k = frame.camera.intrinsics, r = frame.camera.imageResolution
            recorder = try SessionRecorder(dir: dir.path, width: UInt32(r.width), height: UInt32(r.height),
                                           fx: Double(k[0][0]), fy: Double(k[1][1]),
                                           cx: Double(k[2][0]), cy: Double(k[2][1]), jpegQuality: 90)
        }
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
        // The absolute pose; gravity comes from it (ARKit's world is gravity-aligned).
        guard let pose = try? TrackerPose(transform: frame.camera.transform) else { return }
        // With a LiDAR (`configuration.frameSemantics.insert(.sceneDepth)`)
        // its depth map goes with the photograph: the sensor's rays where it
        // sees a wall (within its 5 m), the network's elsewhere
        // (`pushDepthAt` would take the depth map alone, with no network).
        let depth = frame.sceneDepth.flatMap { DepthMap(depth: $0, camera: frame.camera) }
        if let rec = recorder {
            let g = simd_mul(frame.camera.transform.inverse, simd_float4(0, -9.81, 0, 0))
            let gravity = [Double(g.x), Double(-g.y), Double(-g.z)]
            // A recording whose first frame had no depth map takes none
            // later (`sceneDepth` can be nil on the first frames): then the
            // photograph alone.
            let withDepth = depth.map { d in
                (try? rec.pushWithDepth(timestampS: frame.timestamp, image: image, depth: d,
                                        gravity: gravity, worldFromCamera: pose)) != nil
            } ?? false
            if !withDepth {
                try? rec.push(timestampS: frame.timestamp, image: image, gravity: gravity, worldFromCamera: pose)
            }
        }
        let pushed: LocationEstimate?
        if let depth = depth {
            pushed = try? localizer.pushFrameWithDepthAt(timestampS: frame.timestamp, image: image, depth: depth,
                                                         worldFromCamera: pose, gravity: nil, cameraHeightM: nil)
        } else {
            pushed = try? localizer.pushFrameAt(timestampS: frame.timestamp, image: image,
                                                worldFromCamera: pose, gravity: nil)
        }
        if let e = pushed, let t = e.trackerFromMap {
            // A floorplan point (here the plan's origin) in ARKit's world, e.g. for an anchor.
            _ = mapToTracker(transform: t, x: 0, y: 0, worldY: 0)
        }
    }

    func onEstimate(estimate: LocationEstimate) {
        print("x \(estimate.x) y \(estimate.y) ±\(estimate.horizontalAccuracyM) m")
    }

    func onStateChanged(state: LocalizationState, reason: LocalizationReason, hint: String) {
        print("\(state): \(hint)")
    }
}
