// The f3loc Android library (AAR) and a minimal ARCore sample app.
// Not built in this repository's CI (no Android SDK/NDK there): see README.md.
pluginManagement {
    repositories { google(); mavenCentral(); gradlePluginPortal() }
}
dependencyResolutionManagement {
    repositories { google(); mavenCentral() }
}
rootProject.name = "f3loc-android"
include(":f3loc", ":sample")
