//! Gives the shared library an ELF SONAME, `libtexavatars_capi.so.MAJOR`: a host linked with
//! `-ltexavatars_capi` then records that name (not the unversioned development symlink), so a
//! later, ABI-incompatible major version installed beside it is not loaded in its place.
//! `scripts/install_capi.sh` installs the file with the symlinks this name expects.

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    let os = std::env::var("CARGO_CFG_TARGET_OS").unwrap_or_default();
    // SONAMEs are an ELF (GNU ld, lld, gold) notion; macOS and Windows name libraries otherwise.
    if os == "linux" || os.ends_with("bsd") {
        let major = std::env::var("CARGO_PKG_VERSION_MAJOR").expect("cargo sets CARGO_PKG_VERSION_MAJOR");
        println!("cargo:rustc-cdylib-link-arg=-Wl,-soname,libtexavatars_capi.so.{major}");
    }
}
