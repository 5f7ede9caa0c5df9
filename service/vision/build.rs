//! Build step: the JPEG decoder's C side (csrc/jpeg_grey.c, against the system's libjpeg-turbo).

fn main() {
    println!("cargo:rerun-if-changed=csrc/jpeg_grey.c");
    cc::Build::new()
        .file("csrc/jpeg_grey.c")
        .opt_level(2)
        .warnings(true)
        .compile("wv_jpeg_grey");
    println!("cargo:rustc-link-lib=jpeg");
}
