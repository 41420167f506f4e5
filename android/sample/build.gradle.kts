// A minimal sample: ARCore gives camera images and poses, f3loc the place on a floorplan.
plugins {
    id("com.android.application")
    id("org.jetbrains.kotlin.android")
}

android {
    namespace = "org.f3loc.sample"
    compileSdk = 35
    defaultConfig {
        applicationId = "org.f3loc.sample"
        minSdk = 26
        targetSdk = 35
    }
    compileOptions {
        sourceCompatibility = JavaVersion.VERSION_17
        targetCompatibility = JavaVersion.VERSION_17
    }
    kotlinOptions { jvmTarget = "17" }
}

dependencies {
    implementation(project(":f3loc"))
    implementation("com.google.ar:core:1.46.0")
}
