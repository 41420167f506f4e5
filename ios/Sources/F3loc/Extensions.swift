// Conveniences over the uniffi bindings (f3loc.swift) for ARKit apps.
// Not compiled in this repository's CI (no Swift toolchain there).
import ARKit
import Foundation
import simd

extension TrackerPose {
    /// ARKit's `ARCamera.transform` (world_from_camera, the camera looking
    /// along -z, a gravity-aligned y-up world) as the tracker pose
    /// `FloorplanLocalizer.pushFrameAt` takes.
    public init(transform m: simd_float4x4) throws {
        let cols = [m.columns.0, m.columns.1, m.columns.2, m.columns.3]
        self = try trackerPoseFromMatrix(matrix: cols.flatMap { [Double($0.x), Double($0.y), Double($0.z), Double($0.w)] })
    }
}

extension DepthMap {
    /// ARKit's scene depth (`frame.sceneDepth` on a LiDAR device: Float32
    /// metres, 256 × 192) with `camera`'s intrinsics scaled to it, as
    /// `FloorplanLocalizer.pushFrameWithDepthAt` and `pushDepthAt` take it (with
    /// `frame.camera.transform`), and its `confidenceMap`: pixels below
    /// `minConfidence` hold no measurement (the default drops ARKit's
    /// low-confidence pixels, at depth edges and on far or dark surfaces;
    /// `.low` keeps every pixel, as before this parameter existed). A
    /// confidence map of another size or pixel format is not used.
    /// `nil` for another depth pixel format.
    public init?(depth: ARDepthData, camera: ARCamera, minConfidence: ARConfidenceLevel = .medium) {
        let map = depth.depthMap
        guard CVPixelBufferGetPixelFormatType(map) == kCVPixelFormatType_DepthFloat32 else { return nil }
        CVPixelBufferLockBaseAddress(map, .readOnly)
        defer { CVPixelBufferUnlockBaseAddress(map, .readOnly) }
        let w = CVPixelBufferGetWidth(map), h = CVPixelBufferGetHeight(map)
        let stride = CVPixelBufferGetBytesPerRow(map) / MemoryLayout<Float32>.size
        guard let base = CVPixelBufferGetBaseAddress(map)?.assumingMemoryBound(to: Float32.self) else { return nil }
        var values = [Float](repeating: 0, count: w * h)
        for r in 0..<h {
            for c in 0..<w { values[r * w + c] = base[r * stride + c] }
        }
        var confidence: DepthConfidence? = nil
        if let conf = depth.confidenceMap,
           CVPixelBufferGetPixelFormatType(conf) == kCVPixelFormatType_OneComponent8,
           CVPixelBufferGetWidth(conf) == w, CVPixelBufferGetHeight(conf) == h {
            CVPixelBufferLockBaseAddress(conf, .readOnly)
            defer { CVPixelBufferUnlockBaseAddress(conf, .readOnly) }
            if let cb = CVPixelBufferGetBaseAddress(conf)?.assumingMemoryBound(to: UInt8.self) {
                let cs = CVPixelBufferGetBytesPerRow(conf)
                var levels = Data(capacity: w * h)
                for r in 0..<h { levels.append(cb + r * cs, count: w) }
                confidence = DepthConfidence(values: levels, min: UInt8(minConfidence.rawValue))
            }
        }
        // Pixel centres stay on the same rays: (c + 0.5) · s − 0.5.
        let k = camera.intrinsics, res = camera.imageResolution
        let sx = Double(w) / Double(res.width), sy = Double(h) / Double(res.height)
        self.init(samples: .metres(values: values), width: UInt32(w), height: UInt32(h),
                  fx: Double(k[0][0]) * sx, fy: Double(k[1][1]) * sy,
                  cx: (Double(k[2][0]) + 0.5) * sx - 0.5, cy: (Double(k[2][1]) + 0.5) * sy - 0.5,
                  confidence: confidence)
    }
}

/// A listener whose notifications arrive on `queue` (e.g. `.main`, to touch
/// views) instead of the SDK's notifier thread.
public final class ListenerOnQueue: LocalizerListener {
    private let inner: LocalizerListener
    private let queue: DispatchQueue

    public init(_ inner: LocalizerListener, queue: DispatchQueue) {
        self.inner = inner
        self.queue = queue
    }

    public func onEstimate(estimate: LocationEstimate) {
        queue.async { self.inner.onEstimate(estimate: estimate) }
    }

    public func onStateChanged(state: LocalizationState, reason: LocalizationReason, hint: String) {
        queue.async { self.inner.onStateChanged(state: state, reason: reason, hint: hint) }
    }
}

/// Forwards the library's log lines to os_log (subsystem "org.f3loc").
public final class OSLogListener: LogListener {
    private let log = OSLog(subsystem: "org.f3loc", category: "f3loc")

    public init() {}

    public func onLog(level: UInt32, target: String, message: String) {
        let type: OSLogType = level <= 1 ? .error : (level == 2 ? .default : (level == 3 ? .info : .debug))
        os_log("%{public}@: %{public}@", log: log, type: type, target, message)
    }
}
