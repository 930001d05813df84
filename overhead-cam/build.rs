//! Links libapriltag's image helpers: Debian ships them in libapriltag-utils.so, which the
//! package's pkg-config file does not name (`image_u8_destroy` is undefined otherwise).
fn main() {
    println!("cargo:rustc-link-lib=dylib=apriltag-utils");
}
