//! Specialization constants declared in Rust ([`engine::spec_constants!`]) against the SPIR-V
//! of a real kernel (`nn_gemm_conv_u3_s1`): ids, names and types must match both ways, the
//! workgroup size follows `local_size_x_id`, and a kernel created without them is refused. No
//! device needed: [`check_specialized_declaration`] is the check pipeline creation runs.

use engine::kernel::{check_declaration, check_specialized_declaration};
use engine::kernels::nn::gemm::{
    ConvSpec, GemmParams, WgradSpec, NN_GEMM_CONV, NN_GEMM_CONV_FETCH, NN_GEMM_WGRAD, NN_GEMM_WGRAD_FETCH,
};
use engine::{spec_constants, Error};

fn problem(result: engine::Result<[u32; 3]>) -> String {
    match result {
        Err(Error::Kernel { problem, .. }) => problem,
        other => panic!("expected a kernel declaration error, got {other:?}"),
    }
}

fn spec(wg: u32) -> ConvSpec {
    ConvSpec { sg: 8, wg, tm: 4, tn: 32, gx: 8, gy: 4, ns_blocks: 2, cb: 8 }
}

#[test]
fn the_workgroup_size_is_the_specialized_one() {
    for decl in NN_GEMM_CONV.iter().chain(&NN_GEMM_CONV_FETCH) {
        assert_eq!(check_specialized_declaration::<GemmParams, _>(decl, &spec(64)).unwrap(), [64, 1, 1]);
        assert_eq!(check_specialized_declaration::<GemmParams, _>(decl, &spec(96)).unwrap(), [96, 1, 1]);
    }
}

#[test]
fn a_zero_workgroup_is_refused() {
    let p = problem(check_specialized_declaration::<GemmParams, _>(NN_GEMM_CONV[0], &spec(0)));
    assert!(p.contains("workgroup size [0, 1, 1]"), "{p}");
}

#[test]
fn a_specialized_kernel_without_its_constants_is_refused() {
    let p = problem(check_declaration::<GemmParams>(NN_GEMM_CONV[0]));
    assert!(p.contains("specialization constant \"sg\" (constant_id 0) is not declared in Rust"), "{p}");
}

spec_constants! {
    struct Renamed { pub subgroup: u32 = 0, pub wg: u32 = 1, pub tm: u32 = 2, pub tn: u32 = 3,
        pub gx: u32 = 4, pub gy: u32 = 5, pub ns_blocks: u32 = 6, pub cb: u32 = 7 }
}
spec_constants! {
    struct Missing { pub sg: u32 = 0, pub wg: u32 = 1, pub tm: u32 = 2, pub tn: u32 = 3,
        pub gx: u32 = 4, pub gy: u32 = 5, pub ns_blocks: u32 = 6 }
}
spec_constants! {
    struct Extra { pub sg: u32 = 0, pub wg: u32 = 1, pub tm: u32 = 2, pub tn: u32 = 3,
        pub gx: u32 = 4, pub gy: u32 = 5, pub ns_blocks: u32 = 6, pub cb: u32 = 7, pub depth: u32 = 9 }
}
spec_constants! {
    struct Retyped { pub sg: u32 = 0, pub wg: u32 = 1, pub tm: f32 = 2, pub tn: u32 = 3,
        pub gx: u32 = 4, pub gy: u32 = 5, pub ns_blocks: u32 = 6, pub cb: u32 = 7 }
}

#[test]
fn mismatched_declarations_name_the_constant() {
    let decl = &NN_GEMM_CONV[0];
    let p = problem(check_specialized_declaration::<GemmParams, _>(
        decl,
        &Renamed { subgroup: 8, wg: 64, tm: 4, tn: 32, gx: 8, gy: 8, ns_blocks: 1, cb: 8 },
    ));
    assert!(p.contains("constant_id 0 is \"subgroup\" in Rust but \"sg\" in the shader"), "{p}");
    let p = problem(check_specialized_declaration::<GemmParams, _>(
        decl,
        &Missing { sg: 8, wg: 64, tm: 4, tn: 32, gx: 8, gy: 8, ns_blocks: 1 },
    ));
    assert!(p.contains("\"cb\" (constant_id 7) is not declared in Rust"), "{p}");
    let p = problem(check_specialized_declaration::<GemmParams, _>(
        decl,
        &Extra { sg: 8, wg: 64, tm: 4, tn: 32, gx: 8, gy: 8, ns_blocks: 1, cb: 8, depth: 1 },
    ));
    assert!(p.contains("\"depth\" (constant_id 9) is declared in Rust but not in the shader"), "{p}");
    let p = problem(check_specialized_declaration::<GemmParams, _>(
        decl,
        &Retyped { sg: 8, wg: 64, tm: 4.0, tn: 32, gx: 8, gy: 8, ns_blocks: 1, cb: 8 },
    ));
    assert!(p.contains("\"tm\" is F32 in Rust but Int { width: 32, signed: false } in the shader"), "{p}");
}

#[test]
fn the_fetch_kernels_take_their_staged_twins_spec_constants() {
    // Same tiles, same grid: the fetch variants declare the staged kernels' constants.
    let wgrad = WgradSpec { sg: 8, wg: 64, tm: 4, tn: 16, gx: 4, gy: 8, gn: 2, gc: 4 };
    for decl in NN_GEMM_WGRAD.iter().chain(&NN_GEMM_WGRAD_FETCH) {
        assert_eq!(check_specialized_declaration::<GemmParams, _>(decl, &wgrad).unwrap(), [64, 1, 1]);
    }
}
