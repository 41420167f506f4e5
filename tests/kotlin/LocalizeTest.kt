// The uniffi Kotlin bindings on the host JVM (JNA): localize a recorded session,
// with a listener that hears estimates on the SDK's thread, one that throws, and
// bad input that comes back as LocalizerException.
// Usage: java ... LocalizeTestKt MAP_YAML FRAMES_FILE
import java.io.BufferedInputStream
import java.io.DataInputStream
import java.io.FileInputStream
import java.util.concurrent.CountDownLatch
import java.util.concurrent.TimeUnit
import java.util.concurrent.atomic.AtomicInteger
import uniffi.f3loc.*
import org.f3loc.on

fun DataInputStream.d(): Double = java.lang.Double.longBitsToDouble(java.lang.Long.reverseBytes(readLong()))
fun DataInputStream.i(): Int = Integer.reverseBytes(readInt())

class Recorder : LocalizerListener {
    val estimates = AtomicInteger(0)
    val changes = AtomicInteger(0)
    @Volatile var offCallerThread = true
    val caller = Thread.currentThread()
    val firstTracking = CountDownLatch(1)
    override fun onEstimate(estimate: LocationEstimate) {
        if (Thread.currentThread() === caller) offCallerThread = false
        estimates.incrementAndGet()
    }
    override fun onStateChanged(state: LocalizationState, reason: LocalizationReason, hint: String) {
        changes.incrementAndGet()
        if (state == LocalizationState.TRACKING) firstTracking.countDown()
        // A listener that throws must not break the localizer.
        throw IllegalStateException("listener failure on purpose")
    }
}

/** world_from_cur = world_from_prev * prev_from_cur for the tracker's delta m = (t, q x y z w). */
fun compose(p: TrackerPose, m: DoubleArray): TrackerPose {
    val (ax, ay, az, aw) = listOf(p.qx, p.qy, p.qz, p.qw)
    val (tx, ty, tz) = listOf(m[0], m[1], m[2])
    // v = a t a*: t + 2w (u × t) + 2 u × (u × t), u = (ax, ay, az)
    val cx = ay * tz - az * ty; val cy = az * tx - ax * tz; val cz = ax * ty - ay * tx
    val vx = tx + 2 * (aw * cx + ay * cz - az * cy)
    val vy = ty + 2 * (aw * cy + az * cx - ax * cz)
    val vz = tz + 2 * (aw * cz + ax * cy - ay * cx)
    val (bx, by, bz, bw) = listOf(m[3], m[4], m[5], m[6])
    return TrackerPose(
        p.tx + vx, p.ty + vy, p.tz + vz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz)
}

/** Counts the notifications that arrive on the executor's thread, and any that do not. */
class OnExecutor(val thread: () -> Thread?) : LocalizerListener {
    val onIt = AtomicInteger(0)
    val elsewhere = AtomicInteger(0)
    private fun count() { if (Thread.currentThread() === thread()) onIt.incrementAndGet() else elsewhere.incrementAndGet() }
    override fun onEstimate(estimate: LocationEstimate) = count()
    override fun onStateChanged(state: LocalizationState, reason: LocalizationReason, hint: String) = count()
}

class ProgressSeen : DesdfProgressListener {
    val calls = AtomicInteger(0)
    @Volatile var done = 0UL
    @Volatile var total = 0UL
    override fun onProgress(done: ULong, total: ULong) {
        calls.incrementAndGet()
        synchronized(this) { if (done > this.done) this.done = done; this.total = total }
    }
}

class LogCounter : LogListener {
    val lines = AtomicInteger(0)
    override fun onLog(level: UInt, target: String, message: String) {
        if (lines.incrementAndGet() == 1) println("log ($level, $target): $message")
    }
}

fun main(args: Array<String>) {
    val logs = LogCounter()
    setLogListener(logs, 3u)
    val input = DataInputStream(BufferedInputStream(FileInputStream(args[1])))
    val magic = ByteArray(4)
    input.readFully(magic)
    val count = input.i(); val w = input.i(); val h = input.i()
    val fx = input.d(); val fy = input.d(); val cx = input.d(); val cy = input.d()
    println("f3loc ${f3locVersion()}: $count frames of $w x $h")
    // The multi-view path is off by default; the test turns it on with the
    // checkout's models (the harness names them in F3LOC_MODEL_DIR).
    check(defaultSettings().multiViewPath == null)
    val settings = defaultSettings().copy(threads = 1u, multiViewPath = System.getenv("F3LOC_MODEL_DIR"))
    check(settings.multiViewPath != null) { "F3LOC_MODEL_DIR is not set" }
    try {
        FloorplanLocalizer("/nonexistent/map.yaml", settings)
        error("a missing map was accepted")
    } catch (e: LocalizerException.Io) {
        println("missing map: ${e.message}")
    }
    // A negative motion noise is refused.
    try {
        FloorplanLocalizer(args[0], settings.copy(motionNoise = settings.motionNoise.copy(alpha3 = -0.1)))
        error("a negative motion noise was accepted")
    } catch (e: LocalizerException.InvalidArgument) {
        check(e.message!!.contains("noise")) { "message: ${e.message}" }
    }
    check(settings.multiView.fuse && settings.motionNoise.transFloorM > 0.0)
    val loc = FloorplanLocalizer(args[0], settings)
    // A twin that takes the multi-view depth alone (no fusion), fed the first
    // frames: the same estimates until the multi-view model first runs.
    val alone = FloorplanLocalizer(args[0], settings.copy(multiView = settings.multiView.copy(fuse = false)))
    var earlyFused = 0
    var differ = 0
    // A QA recording of the first 20 frames, as an app would make it.
    val recDir = java.nio.file.Files.createTempDirectory("f3loc-rec").toFile()
    val recorder = SessionRecorder(recDir.path, w.toUInt(), h.toUInt(), fx, fy, cx, cy, 90u)
    // A twin fed absolute tracker poses (the deltas composed from the first
    // camera's frame) with the IMU's gravity: the same estimates.
    val at = FloorplanLocalizer(args[0], settings)
    // A twin whose floorplan comes from memory, as from an app's assets.
    val yaml = java.io.File(args[0]).readText()
    val imageName = yaml.lines().first { it.startsWith("image:") }.substringAfter(":").trim()
    val png = java.io.File(java.io.File(args[0]).parentFile, imageName).readBytes()
    val mem = FloorplanLocalizer.fromBytes(yaml, png, null, settings, null, null)
    // The memory twin's notifications on an executor of the app's.
    var executorThread: Thread? = null
    val executor = java.util.concurrent.Executors.newSingleThreadExecutor { r -> Thread(r, "app-executor").also { it.isDaemon = true; executorThread = it } }
    val onExecutor = OnExecutor { executorThread }
    mem.setListener(onExecutor.on(executor))
    try {
        FloorplanLocalizer.fromBytes(yaml, png, null, settings, "{}", null)
        error("a manifest without its ONNX bytes was accepted")
    } catch (e: LocalizerException.InvalidArgument) {
        check(e.message!!.contains("model_onnx")) { "message: ${e.message}" }
    }
    var pose = trackerPoseFromMatrix(List(16) { if (it % 5 == 0) 1.0 else 0.0 })
    check(pose.qw == 1.0 && pose.tx == 0.0) { "identity matrix: $pose" }
    try {
        trackerPoseFromMatrix(List(16) { 2.0 })
        error("a matrix that is no pose was accepted")
    } catch (e: LocalizerException.InvalidArgument) {
        check(e.message!!.contains("matrix")) { "message: ${e.message}" }
    }
    val rec = Recorder()
    loc.setListener(rec)
    check(loc.estimate() == null)
    var within = 0
    var refused = false
    var fused = 0
    var firstImg: CameraImage? = null
    var firstG = DoubleArray(3)
    for (i in 0 until count) {
        val t = input.d()
        val g = DoubleArray(3) { input.d() }
        val m = DoubleArray(7) { input.d() }
        val truth = DoubleArray(3) { input.d() }
        val rgb = ByteArray(w * h * 3)
        input.readFully(rgb)
        val img = CameraImage(rgb, w.toUInt(), h.toUInt(), (w * 3).toUInt(), ImageFormat.RGB8, fx, fy, cx, cy)
        val motion = TrackerMotion(m[0], m[1], m[2], m[3], m[4], m[5], m[6])
        if (i == 0) { firstImg = img; firstG = g }
        if (i == 4) {
            try {
                loc.pushFrame(t, img, Double.NaN, 9.8, 0.0, motion)
            } catch (e: LocalizerException.InvalidArgument) {
                refused = e.message!!.contains("gravity")
                println("refused as expected: ${e.message}")
            }
        }
        val e = loc.pushFrame(t, img, g[0], g[1], g[2], motion)
        if (i + 10 >= count && Math.hypot(e.x - truth[0], e.y - truth[1]) <= 1.0) within++
        check(!e.fused || e.keyframe) { "frame $i: fused but not a keyframe" }
        if (e.fused) fused++
        if (i < 20) {
            val em = mem.pushFrame(t, img, g[0], g[1], g[2], motion)
            check(em.x == e.x && em.y == e.y) { "frame $i: the floorplan from memory differs" }
            if (i > 0) pose = compose(pose, m)
            recorder.push(t, img, g.toList(), pose)
            val e3 = at.pushFrameAt(t, img, pose, g.toList())
            check(Math.abs(e3.x - e.x) < 1e-6 && Math.abs(e3.y - e.y) < 1e-6 && e3.state == e.state) {
                "frame $i: absolute poses gave (${e3.x}, ${e3.y}), deltas (${e.x}, ${e.y})"
            }
            val tfm = e3.trackerFromMap!!
            val back = trackerToMap(tfm, mapToTracker(tfm, 1.5, 2.5, 0.0))
            check(Math.abs(back[0] - 1.5) < 1e-9 && Math.abs(back[1] - 2.5) < 1e-9) { "round trip $back" }
            check(e.trackerFromMap == null) { "a transform without a pose" }
        }
        if (i < 40) {
            val e2 = alone.pushFrame(t, img, g[0], g[1], g[2], motion)
            check(e2.fused == e.fused) { "frame $i: the multi-view model ran in one twin only" }
            if (e.fused) earlyFused++
            if (earlyFused == 0) {
                check(e2.x == e.x && e2.y == e.y && e2.yaw == e.yaw) { "frame $i: twins differ before the multi-view model ran" }
            } else if (e2.x != e.x || e2.y != e.y || e2.yaw != e.yaw) {
                differ++
            }
        }
        if (e.keyframe && i % 40 == 0) println("frame $i: x ${"%.2f".format(e.x)} y ${"%.2f".format(e.y)} ${e.state} ${e.hint}")
    }
    check(rec.firstTracking.await(10, TimeUnit.SECONDS)) { "the listener never heard of tracking" }
    Thread.sleep(200)
    println("Kotlin: $within of the last 10 frames within 1 m; listener: ${rec.estimates.get()} estimates, ${rec.changes.get()} state changes, off the caller's thread: ${rec.offCallerThread}")
    loc.setListener(null)
    // A photograph with its depth map (a wall 2 m ahead fills the view of a
    // 64 x 48 depth camera): the network runs, the sensor's rays are taken;
    // a depth map of the wrong size is refused by name; the depth settings
    // reach the localizer (a reach outside the range is refused).
    check(settings.depth.maxRangeM == 10.0 && settings.depth.wallTopAboveFloorM == 1.0 &&
        settings.depth.fusedWeight == 2u) { "${settings.depth}" }
    val flat = DepthMap(DepthSamples.Metres(List(64 * 48) { 2.0f }), 64u, 48u, 40.0, 40.0, 31.5, 23.5)
    val still = TrackerMotion(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    FloorplanLocalizer(args[0], settings.copy(depth = settings.depth.copy(maxRangeM = 5.0))).use {
        val e = it.pushFrameWithDepth(0.0, firstImg!!, flat, firstG[0], firstG[1], firstG[2], null, still)
        check(e.keyframe) { "a photograph with depth: $e" }
        try {
            it.pushFrameWithDepth(1.0, firstImg!!, flat.copy(width = 65u), firstG[0], firstG[1], firstG[2], null, still)
            error("a depth map of the wrong size was accepted")
        } catch (e: LocalizerException.InvalidArgument) {
            check(e.message!!.contains("depth")) { e.message!! }
        }
        // With ARKit's confidence levels (2: high): taken; a plane of the
        // wrong size is refused by name.
        val sure = DepthConfidence(ByteArray(64 * 48) { 2 }, 1u)
        // The plane is read: a minimum above every pixel's level leaves a
        // fresh localizer with nothing observed, the same plane at 1 does not.
        for (min in listOf(3, 1)) {
            FloorplanLocalizer(args[0], settings).use { fresh ->
                val d = fresh.pushDepth(0.0, flat.copy(confidence = sure.copy(min = min.toUByte())), 0.0, 9.81, 0.0, null, still)
                check((d.state == LocalizationState.INITIALIZING) == (min == 3)) { "confidence minimum $min: $d" }
            }
        }
        check(it.pushFrameWithDepth(2.0, firstImg!!, flat.copy(confidence = sure), firstG[0], firstG[1], firstG[2], null, still).frame == 1uL) { "a depth map with confidence" }
        try {
            it.pushFrameWithDepth(3.0, firstImg!!, flat.copy(confidence = sure.copy(values = sure.values.copyOf(64 * 48 - 1))), firstG[0], firstG[1], firstG[2], null, still)
            error("a short confidence plane was accepted")
        } catch (e: LocalizerException.InvalidArgument) {
            check(e.message!!.contains("depth.confidence")) { e.message!! }
        }
    }
    try {
        FloorplanLocalizer(args[0], settings.copy(depth = settings.depth.copy(maxRangeM = -1.0)))
        error("a negative reach was accepted")
    } catch (e: LocalizerException.InvalidArgument) {
        check(e.message!!.contains("depth.")) { e.message!! }
    }
    try {
        FloorplanLocalizer(args[0], settings.copy(depth = settings.depth.copy(fusedWeight = 0u)))
        error("a fused weight of 0 was accepted")
    } catch (e: LocalizerException.InvalidArgument) {
        check(e.message!!.contains("depth.fused_weight")) { e.message!! }
    }
    // ... and a recorder keeps it beside the photograph.
    val depthDir = java.nio.file.Files.createTempDirectory("f3loc-depth").toFile()
    val origin = trackerPoseFromMatrix(List(16) { k -> if (k % 5 == 0) 1.0 else 0.0 })
    SessionRecorder(depthDir.path, w.toUInt(), h.toUInt(), fx, fy, cx, cy, 90u).use { r ->
        r.pushWithDepth(0.0, firstImg!!, flat, firstG.toList(), origin)
        r.finish()
    }
    check(java.io.File(depthDir, "depth/000000.png").exists()) { "no depth image recorded" }
    check(java.io.File(depthDir, "session.json").readText().contains("\"depth\"")) { "no depth stream recorded" }
    // A depth sensor's scan instead of a frame: 11 rays, left to right.
    val scan = listOf(2.0f, 2.1f, 2.3f, 2.6f, 3.0f, 3.2f, 3.0f, 2.6f, 2.3f, 2.1f, 2.0f)
    var scanRefused = false
    try {
        loc.pushRays(1000.0, scan + 9.0f, 0.0, 0.0, 0.0)
    } catch (e: LocalizerException.InvalidArgument) {
        scanRefused = e.message!!.contains("rays")
    }
    check(scanRefused) { "12 rays were not refused" }
    check(loc.pushRays(1000.0, scan, 0.3, 0.0, 0.0).keyframe) { "a scan after 0.3 m is a keyframe" }
    check(loc.pushRays(1000.5, scan.subList(2, 9), 0.3, 0.0, 0.0).keyframe) { "7 centred rays are a scan" }
    // For scans only: no model is loaded (this path does not exist).
    val scansOnly = FloorplanLocalizer(args[0], settings.copy(modelPath = "/nonexistent/models", scansOnly = true))
    check(scansOnly.pushRays(0.0, scan, 0.0, 0.0, 0.0).keyframe) { "the first scan is a keyframe" }
    // Floors too large for one dense belief go coarse to fine by default;
    // this one is small: dense, with or without the policy.
    check(settings.largeFloor?.coarseCellM == 0.5 && settings.largeFloor?.windowM == 40.0) { "${settings.largeFloor}" }
    check(!scansOnly.largeFloor().coarseToFine) { "${scansOnly.largeFloor()}" }
    scansOnly.close()
    FloorplanLocalizer(args[0], settings.copy(modelPath = "/nonexistent/models", scansOnly = true, largeFloor = null)).use {
        check(it.largeFloor() == LargeFloorState(false, false, false, 0.0, 0.0, 0UL, 0UL)) { "${it.largeFloor()}" }
    }
    // A policy out of range is refused, naming its field.
    try {
        FloorplanLocalizer(args[0], settings.copy(modelPath = "/nonexistent/models", scansOnly = true,
            largeFloor = settings.largeFloor!!.copy(windowM = 5.0)))
        error("a 5 m window was accepted")
    } catch (e: LocalizerException.InvalidArgument) {
        check(e.message!!.contains("large_floor.window_m")) { e.message!! }
    }
    // λ follows the rays' fit by default; an app may fix it instead, and an
    // adaptation out of range is refused, naming its field.
    check(settings.lambdaM == 5.0 && settings.adaptiveLambda == AdaptiveLambdaSettings(10.0, 5.0, 30.0, 0.2)) {
        "${settings.lambdaM} ${settings.adaptiveLambda}"
    }
    FloorplanLocalizer(args[0], settings.copy(modelPath = "/nonexistent/models", scansOnly = true,
        lambdaM = 12.0, adaptiveLambda = null)).use {
        check(it.pushRays(0.0, scan, 0.0, 0.0, 0.0).keyframe) { "a fixed λ takes scans" }
    }
    for ((bad, field) in listOf(
        settings.copy(lambdaM = 0.0) to "filter.lambda",
        settings.copy(adaptiveLambda = settings.adaptiveLambda!!.copy(maxM = 1.0)) to "adaptive_lambda.max_m")) {
        try {
            FloorplanLocalizer(args[0], bad.copy(modelPath = "/nonexistent/models", scansOnly = true))
            error("$field out of range was accepted")
        } catch (e: LocalizerException.InvalidArgument) {
            check(e.message!!.contains(field)) { e.message!! }
        }
    }
    // A DESDF cache directory and the build's progress: the first localizer
    // builds it (progress up to its total) and caches it, the second loads it.
    val cacheDir = java.nio.file.Files.createTempDirectory("f3loc-desdf").toFile()
    val seen = ProgressSeen()
    val cached = settings.copy(modelPath = "/nonexistent/models", scansOnly = true,
        desdfCacheDir = cacheDir.path, desdfProgress = seen)
    FloorplanLocalizer(args[0], cached).use { }
    check(seen.calls.get() >= 2 && seen.total > 0UL && seen.done == seen.total) {
        "progress: ${seen.calls.get()} calls, ${seen.done} of ${seen.total}"
    }
    check(cacheDir.listFiles()!!.size == 1) { "no DESDF cache in $cacheDir" }
    seen.calls.set(0)
    FloorplanLocalizer(args[0], cached).use { }
    check(seen.calls.get() == 0) { "the cached DESDF was rebuilt" }
    cacheDir.deleteRecursively()
    // An IMDF venue: one floorplan per level, placed on Earth; a localizer on
    // its ground floor takes a WGS84 fix, a plan without a georeference
    // refuses one.
    val venueDir = java.nio.file.Files.createTempDirectory("f3loc-venue").toFile()
    val venue = importImdf(args[2], venueDir.path, 0.0)
    check(venue.levels.map { it.ordinal } == listOf(0, 1)) { "levels: ${venue.levels}" }
    check(venue.levels.all { it.doors > 0u && it.connectors == 2u }) { "${venue.levels}" }
    FloorplanLocalizer(venue.levels[0].floorplanYaml, settings.copy(modelPath = "/nonexistent/models", scansOnly = true)).use {
        it.applyFixWgs84(venue.latitude, venue.longitude, 1.0)
    }
    var geoRefused = false
    try {
        FloorplanLocalizer(args[0], settings.copy(modelPath = "/nonexistent/models", scansOnly = true)).use {
            it.applyFixWgs84(venue.latitude, venue.longitude, 1.0)
        }
    } catch (e: LocalizerException.InvalidArgument) {
        geoRefused = e.message!!.contains("latitude")
    }
    check(geoRefused) { "a WGS84 fix on a plan without a georeference was not refused" }
    // The venue localizer over both levels, without an initial level: both
    // are searched; climbing 2 m leaves only the first floor (the ground
    // floor's hypothesis moves up, the first floor has none above it).
    VenueLocalizer(venue.venueYaml, settings.copy(modelPath = "/nonexistent/models", scansOnly = true), null).use { vl ->
        val flat = List(11) { 2.0f }
        val first = vl.pushRays(0.0, flat, 0.0, 0.0, 0.0, 0.0)
        check(first.levelCandidates == 2u && first.levelCertainty < 1.0) { "first scan: $first" }
        check(vl.candidateLevels().size == 2) { "${vl.candidateLevels()}" }
        val up = vl.pushRays(1.0, flat, 0.0, 0.0, 0.0, 2.0)
        check(up.levelChanged && up.levelOrdinal == 1 && up.levelCandidates == 1u) { "after the climb: $up" }
        check(vl.activeLevel() == venue.levels[1].id && up.location.level == venue.levels[1].id) { "active ${vl.activeLevel()}" }
        var refusedRays = false
        try {
            vl.pushRays(2.0, List(4) { 2.0f }, 0.0, 0.0, 0.0, 0.0)
        } catch (e: LocalizerException.InvalidArgument) {
            refusedRays = true
        }
        check(refusedRays) { "4 rays were accepted" }
    }
    // A venue of scans only takes depth maps (the 2 m wall above).
    VenueLocalizer(venue.venueYaml, settings.copy(modelPath = "/nonexistent/models", scansOnly = true), null).use { vl ->
        val e = vl.pushDepth(0.0, flat, 0.0, 9.81, 0.0, null, still)
        check(e.location.keyframe && e.levelCandidates == 2u) { "a depth map on a venue: $e" }
    }
    var levelRefused = false
    try {
        VenueLocalizer(venue.venueYaml, settings.copy(modelPath = "/nonexistent/models", scansOnly = true), "no-such-level").close()
    } catch (e: LocalizerException.InvalidArgument) {
        levelRefused = e.message!!.contains("initial_level")
    }
    check(levelRefused) { "an unknown initial level was not refused" }
    try {
        importImdf(args[0], venueDir.path, 0.0)
        error("a YAML file was imported as IMDF")
    } catch (e: LocalizerException) {}
    venueDir.deleteRecursively()
    loc.close()
    alone.close()
    at.close()
    recorder.finish()
    check(java.io.File(recDir, "frames.jsonl").readLines().size == 20) { "the recorder did not write 20 frames" }
    check(java.io.File(recDir, "frames/000019.jpg").length() > 0) { "no JPEG for frame 19" }
    try {
        recorder.push(1e6, CameraImage(ByteArray(w * h * 3), w.toUInt(), h.toUInt(), (w * 3).toUInt(), ImageFormat.RGB8, fx, fy, cx, cy), listOf(0.0, 9.8, 0.0), pose)
        error("a push after finish was accepted")
    } catch (e: LocalizerException.InvalidArgument) {}
    recorder.close()
    recDir.deleteRecursively()
    mem.setListener(null)
    executor.shutdown()
    check(executor.awaitTermination(10, TimeUnit.SECONDS))
    check(onExecutor.onIt.get() > 0 && onExecutor.elsewhere.get() == 0) {
        "executor: ${onExecutor.onIt.get()} notifications on it, ${onExecutor.elsewhere.get()} elsewhere"
    }
    mem.close()
    check(earlyFused > 0 && differ > 0) { "multiView.fuse = false: $earlyFused multi-view keyframes, $differ estimates differ" }
    check(refused) { "NaN gravity was not refused" }
    check(rec.offCallerThread) { "the listener ran on the caller's thread" }
    check(rec.estimates.get() > 0 && rec.changes.get() > 0)
    check(fused > 0) { "the bundled models never fused mono and multi-view" }
    check(within == 10) { "not localized" }
    check(logs.lines.get() > 0) { "no log line reached the listener" }
    setLogListener(null, 0u)
}
