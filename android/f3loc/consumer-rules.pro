# uniffi (JNA) and the JNI camera path look classes up by name.
-keep class uniffi.f3loc.** { *; }
-keep class org.f3loc.CameraPath { *; }
-keep class com.sun.jna.** { *; }
