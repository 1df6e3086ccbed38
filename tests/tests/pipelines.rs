//! Pipelines built once per context and shared, and the context's pipeline cache: a kernel made
//! twice on one context runs one pipeline (and one made on another context does not), a wrong
//! push-constant struct is still refused once the pipeline exists, the cache's data loads into
//! another context of the same device, and data for another device, a damaged header or a
//! truncated file are told apart (ignored, refused, refused).

use engine::kernels::fill::{FillParams, FILL};
use engine::kernels::scan::ScanParams;
use engine::Kernel;
use texavatars_tests::gpu;

#[test]
fn a_kernel_made_twice_on_a_context_shares_its_pipeline() {
    let gpu = gpu();
    let a = Kernel::<FillParams>::new(&gpu, &FILL).unwrap();
    let b = Kernel::<FillParams>::new(&gpu, &FILL).unwrap();
    assert!(a.shares_pipeline_with(&b), "the second fill kernel built its own pipeline");
    let other = texavatars_tests::gpu();
    let c = Kernel::<FillParams>::new(&other, &FILL).unwrap();
    assert!(!a.shares_pipeline_with(&c), "a pipeline was shared across contexts");
    // The interface is checked every time, built or not.
    let e = Kernel::<ScanParams>::new(&gpu, &FILL).unwrap_err().to_string();
    assert!(e.contains("fill"), "{e}");
    drop((a, b));
    // Rebuilt once nothing holds it (the store keeps no pipeline alive).
    let d = Kernel::<FillParams>::new(&gpu, &FILL).unwrap();
    let e2 = Kernel::<FillParams>::new(&gpu, &FILL).unwrap();
    assert!(d.shares_pipeline_with(&e2));
}

#[test]
fn the_pipeline_cache_round_trips_and_foreign_data_is_told_apart() {
    let gpu = gpu();
    let _kernel = Kernel::<FillParams>::new(&gpu, &FILL).unwrap();
    let data = gpu.pipeline_cache_data().unwrap();
    assert!(data.len() >= 32, "{} bytes: no header", data.len());
    let other = texavatars_tests::gpu();
    assert!(other.load_pipeline_cache(&data).unwrap(), "this device's own cache was ignored");
    // Another device's UUID: ignored, not an error (a driver update does this to every cache).
    let mut foreign = data.clone();
    foreign[16] ^= 0xff;
    assert!(!other.load_pipeline_cache(&foreign).unwrap(), "another device's cache was loaded");
    // Not a pipeline cache: refused with the reason.
    let mut version = data.clone();
    version[4] = 7;
    let e = other.load_pipeline_cache(&version).unwrap_err().to_string();
    assert!(e.contains("header version 7"), "{e}");
    let e = other.load_pipeline_cache(&data[..20]).unwrap_err().to_string();
    assert!(e.contains("20 bytes"), "{e}");
    let mut length = data.clone();
    length[0..4].copy_from_slice(&(data.len() as u32 + 1).to_le_bytes());
    let e = other.load_pipeline_cache(&length).unwrap_err().to_string();
    assert!(e.contains("claims"), "{e}");
    let _after = Kernel::<FillParams>::new(&other, &FILL).unwrap();
}
