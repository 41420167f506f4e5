//! uniffi's binding generator, built from this crate's uniffi version:
//! `cargo run --profile tool -p uniffi-bindgen -- generate
//! --library target/release/libf3loc.so --language kotlin --out-dir bindings/kotlin`
//! (`tools/generate-bindings.sh` does both languages).
fn main() {
    uniffi::uniffi_bindgen_main()
}
