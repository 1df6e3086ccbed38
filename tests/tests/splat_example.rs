//! The render example writes a PNG of the right size whose content is a render (not blank,
//! not a constant), and leaves no temporary file behind.

#[path = "../../engine/examples/render_gaussians.rs"]
mod render_gaussians;

use texavatars_tests::gpu;

#[test]
fn render_example_writes_a_png() {
    let gpu = gpu();
    let dir = std::env::temp_dir().join(format!("texavatars-render-example-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("gaussians.png");
    let rendered = render_gaussians::run(&gpu, 2000, 97, 61, &out).expect("render example");
    assert!(rendered.intersections > 2000, "{} intersections", rendered.intersections);
    let png = image::open(&out).expect("the PNG decodes").to_rgb8();
    assert_eq!(png.dimensions(), (97, 61));
    let distinct: std::collections::HashSet<[u8; 3]> = png.pixels().map(|p| p.0).collect();
    assert!(distinct.len() > 100, "only {} distinct colours", distinct.len());
    assert!(rendered.mean > 0.06 && rendered.mean < 0.9, "mean {}", rendered.mean);
    let leftovers: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(leftovers.len(), 1, "only the PNG remains: {leftovers:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}
