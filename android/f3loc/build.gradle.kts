// The AAR: the uniffi Kotlin bindings (../../bindings/kotlin), the JNI camera
// path (src/main/java/org/f3loc/CameraPath.java) and jniLibs/<abi>/ with
// libf3loc.so and libonnxruntime.so, filled by ../scripts/build-jni-libs.sh.
plugins {
    id("com.android.library")
    id("org.jetbrains.kotlin.android")
}

android {
    namespace = "org.f3loc"
    compileSdk = 35
    defaultConfig {
        minSdk = 26
        consumerProguardFiles("consumer-rules.pro")
    }
    sourceSets["main"].apply {
        java.srcDirs("src/main/java", "../../bindings/kotlin")
        jniLibs.srcDirs("src/main/jniLibs")
        // The default model and its manifest ship as assets; copy them to
        // files/ on first run and pass that path as LocalizerSettings.modelPath.
        assets.srcDirs("../../models")
    }
    compileOptions {
        sourceCompatibility = JavaVersion.VERSION_17
        targetCompatibility = JavaVersion.VERSION_17
    }
    kotlinOptions { jvmTarget = "17" }
}

dependencies {
    // uniffi's Kotlin bindings call the library through JNA.
    implementation("net.java.dev.jna:jna:5.14.0@aar")
}
