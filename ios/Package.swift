// swift-tools-version:5.9
// The f3loc Swift package: the uniffi Swift bindings (../bindings/swift, copied
// into Sources/F3loc by scripts/build-xcframework.sh) over F3locFFI.xcframework
// (libf3loc.a for iOS devices and the simulator, with ONNX Runtime).
// Not built in this repository's CI (no Xcode there): see README.md.
import PackageDescription

let package = Package(
    name: "F3loc",
    platforms: [.iOS(.v15)],
    products: [
        .library(name: "F3loc", targets: ["F3loc"]),
    ],
    targets: [
        .binaryTarget(name: "F3locFFI", path: "build/F3locFFI.xcframework"),
        .binaryTarget(name: "onnxruntime", path: "build/onnxruntime.xcframework"),
        .target(
            name: "F3loc",
            dependencies: ["F3locFFI", "onnxruntime"],
            path: "Sources/F3loc",
            resources: [.copy("Resources/mono.onnx"), .copy("Resources/mono.json")],
            linkerSettings: [.linkedFramework("CoreML"), .linkedLibrary("c++")]
        ),
    ]
)
