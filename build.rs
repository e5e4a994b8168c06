//! Compiles the OpenVDB point bridge only when the `openvdb` feature is on, so a default build
//! needs no C++ toolchain or system OpenVDB.
fn main() {
    println!("cargo:rerun-if-changed=src/cache/vdb/points_bridge.cpp");
    if std::env::var_os("CARGO_FEATURE_OPENVDB").is_none() {
        return;
    }
    cc::Build::new()
        .cpp(true)
        .std("c++17")
        .file("src/cache/vdb/points_bridge.cpp")
        .include("/usr/include")
        .flag_if_supported("-Wno-deprecated-declarations")
        .compile("splatbake_openvdb_bridge");
    for lib in ["openvdb", "tbb", "Imath"] {
        println!("cargo:rustc-link-lib={lib}");
    }
}
