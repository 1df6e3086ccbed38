//! Integration tests for `engine::reflect` against hand-written SPIR-V fixtures
//! (`tests/fixtures/*.spvasm`, assembled into the committed `*.spv` with
//! `spirv-as`; each `.spvasm` names its exact build command) and against
//! corrupted or hand-built modules.

use engine::reflect::{
    reflect, words_from_bytes, DescriptorKind, PushConstantBlock, PushConstantMember, ReflectError, ReflectedBinding,
    ShaderInterface, SpecConstant, SpecType, SPIRV_MAGIC,
};

const BASIC: &[u8] = include_bytes!("fixtures/basic.spv");
const BUFFER_BLOCK: &[u8] = include_bytes!("fixtures/buffer_block.spv");
const LOCAL_SIZE_ID: &[u8] = include_bytes!("fixtures/local_size_id.spv");

fn words(bytes: &[u8]) -> Vec<u32> {
    words_from_bytes(bytes).expect("fixture is valid SPIR-V")
}

const U32: Option<SpecType> = Some(SpecType::Int { width: 32, signed: false });
const F32: Option<SpecType> = Some(SpecType::Float { width: 32 });

fn member(name: &str, offset: u32, size: u32, scalar: Option<SpecType>) -> PushConstantMember {
    PushConstantMember { name: name.into(), offset, size, scalar }
}

/// The fixtures' push-constant block (named `Push`) of `size` bytes.
fn push(size: u32, members: Vec<PushConstantMember>) -> Option<PushConstantBlock> {
    Some(PushConstantBlock { block_name: "Push".into(), size, members })
}

fn binding(
    set: u32,
    binding: u32,
    variable_name: &str,
    block_name: &str,
    kind: DescriptorKind,
    non_writable: bool,
    non_readable: bool,
) -> ReflectedBinding {
    ReflectedBinding {
        set,
        binding,
        variable_name: variable_name.into(),
        block_name: block_name.into(),
        kind,
        non_writable,
        non_readable,
    }
}

#[test]
fn basic_fixture_bindings_and_push_constants() {
    use DescriptorKind::*;
    let iface = reflect(&words(BASIC)).unwrap();
    let expected = ShaderInterface {
        entry_point: "main".into(),
        local_size: [256, 1, 1],
        bindings: vec![
            binding(0, 0, "src", "InBuf", StorageBuffer, true, false),
            binding(0, 1, "dst", "OutBuf", StorageBuffer, false, true),
            binding(0, 2, "params", "Params", UniformBuffer, false, false),
            // Only one of two members is NonWritable: not readonly as a whole.
            binding(1, 0, "scratch", "Scratch", StorageBuffer, false, false),
        ],
        push_constants: push(
            48,
            vec![
                member("count", 0, 4, U32),
                member("gain", 4, 4, F32),
                member("tint", 16, 16, F32),
                member("lanes", 32, 16, U32),
            ],
        ),
        spec_constants: vec![],
        local_size_spec: [None; 3],
    };
    assert_eq!(iface, expected);
}

#[test]
fn buffer_block_fixture_old_style_ssbo_matrices_and_workgroup_builtin() {
    let iface = reflect(&words(BUFFER_BLOCK)).unwrap();
    // WorkgroupSize (spec constant default 64, then 2, 1) overrides LocalSize 1 1 1.
    assert_eq!(iface.local_size, [64, 2, 1]);
    // x comes from SpecId 0 (an unnamed uint constant), so a specialization changes it.
    assert_eq!(
        iface.spec_constants,
        vec![SpecConstant { id: 0, name: String::new(), ty: SpecType::Int { width: 32, signed: false }, default: 64 }]
    );
    assert_eq!(iface.local_size_spec, [Some(0), None, None]);
    assert_eq!(iface.specialized_local_size(&[(0, 128)]), [128, 2, 1]);
    assert_eq!(iface.specialized_local_size(&[(7, 128)]), [64, 2, 1]);
    assert_eq!(
        iface.bindings,
        vec![
            binding(0, 0, "target", "", DescriptorKind::Other("storage image".into()), false, false),
            // Anonymous variable, readonly via the variable's own decoration.
            binding(2, 3, "", "Data", DescriptorKind::StorageBuffer, true, false),
        ]
    );
    assert_eq!(
        iface.push_constants,
        push(
            128,
            vec![
                member("m", 0, 64, F32),
                member("inner", 64, 12, None),
                // Row-major mat2x3 with MatrixStride 16: 3 rows x 16 bytes.
                member("rot", 80, 48, F32),
            ]
        )
    );
}

#[test]
fn local_size_id_fixture_picks_compute_entry_and_reports_unlisted_variables() {
    let iface = reflect(&words(LOCAL_SIZE_ID)).unwrap();
    assert_eq!(iface.entry_point, "cs_main");
    assert_eq!(iface.local_size, [8, 4, 1]);
    assert_eq!(
        iface.bindings,
        vec![
            binding(0, 4, "unused", "Unused", DescriptorKind::StorageBuffer, false, false),
            binding(0, 5, "out_buf", "Out", DescriptorKind::StorageBuffer, false, true),
        ]
    );
    assert_eq!(iface.push_constants, None);
}

#[test]
fn byte_swapped_modules_are_accepted() {
    let native = reflect(&words(BASIC)).unwrap();
    let swapped_bytes: Vec<u8> = BASIC.chunks_exact(4).flat_map(|c| [c[3], c[2], c[1], c[0]]).collect();
    let from_bytes = words_from_bytes(&swapped_bytes).unwrap();
    assert_eq!(from_bytes[0], SPIRV_MAGIC);
    assert_eq!(reflect(&from_bytes).unwrap(), native);

    let swapped_words: Vec<u32> = words(BASIC).iter().map(|w| w.swap_bytes()).collect();
    assert_eq!(reflect(&swapped_words).unwrap(), native);
}

#[test]
fn bad_magic_is_not_spirv() {
    let mut bytes = BASIC.to_vec();
    bytes[0] ^= 0xff;
    assert!(matches!(words_from_bytes(&bytes), Err(ReflectError::NotSpirv(_))));
    let mut w = words(BASIC);
    w[0] = 0xdead_beef;
    assert!(matches!(reflect(&w), Err(ReflectError::NotSpirv(_))));
}

#[test]
fn odd_byte_length_and_short_inputs_are_not_spirv() {
    for len in [BASIC.len() - 1, BASIC.len() - 2, BASIC.len() - 3, 3, 1] {
        assert!(matches!(words_from_bytes(&BASIC[..len]), Err(ReflectError::NotSpirv(_))), "len {len}");
    }
    assert!(matches!(words_from_bytes(&[]), Err(ReflectError::NotSpirv(_))));
    assert!(matches!(words_from_bytes(&BASIC[..16]), Err(ReflectError::NotSpirv(_))));
    assert!(matches!(reflect(&[]), Err(ReflectError::NotSpirv(_))));
    assert!(matches!(reflect(&words(BASIC)[..4]), Err(ReflectError::NotSpirv(_))));
}

#[test]
fn truncated_instruction_reports_its_position() {
    let w = words(BASIC);
    // Walk to the first multi-word instruction past a few, and cut inside it.
    let mut at = 5;
    let mut seen = 0;
    loop {
        let count = (w[at] >> 16) as usize;
        if count > 1 && seen >= 3 {
            break;
        }
        at += count;
        seen += 1;
    }
    let cut = &w[..at + 1];
    assert_eq!(reflect(cut), Err(ReflectError::Truncated { at_word: at }));
}

#[test]
fn zero_word_count_is_rejected() {
    let mut w = words(BASIC);
    w[5] = 0x0000_0011; // opcode OpCapability, word count 0
    assert_eq!(reflect(&w), Err(ReflectError::ZeroWordCount { at_word: 5 }));
}

#[test]
fn module_without_compute_entry_point() {
    let mut w = words(BASIC);
    let mut at = 5;
    while w[at] & 0xffff != 15 {
        at += (w[at] >> 16) as usize;
    }
    w[at + 1] = 0; // Vertex
    assert_eq!(reflect(&w), Err(ReflectError::NoComputeEntryPoint));
}

/// Builds a module from `(opcode, operands)` pairs, for shapes the fixtures
/// cannot express because `spirv-as`/`spirv-val` would reject them.
fn module(instructions: &[(u32, Vec<u32>)]) -> Vec<u32> {
    let mut w = vec![SPIRV_MAGIC, 0x0001_0300, 0, 100, 0];
    for (opcode, operands) in instructions {
        w.push(((operands.len() as u32 + 1) << 16) | opcode);
        w.extend_from_slice(operands);
    }
    w
}

fn string(s: &str) -> Vec<u32> {
    let mut bytes = s.as_bytes().to_vec();
    bytes.resize((bytes.len() / 4 + 1) * 4, 0);
    bytes.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
}

/// A compute entry `%1 "m"` with LocalSize 1 1 1, a u32 `%2`, a push-constant
/// struct `%10` whose members are `members`, pointer `%11` and variable `%12`.
fn push_constant_module(members: Vec<u32>, extra: Vec<(u32, Vec<u32>)>) -> Vec<u32> {
    let mut entry = vec![5, 1];
    entry.extend(string("m"));
    let mut inst = vec![(15, entry), (16, vec![1, 17, 1, 1, 1]), (72, vec![10, 0, 35, 0]), (21, vec![2, 32, 0])];
    inst.extend(extra);
    let mut strukt = vec![10];
    strukt.extend(members);
    inst.push((30, strukt));
    inst.push((32, vec![11, 9, 10]));
    inst.push((59, vec![11, 12, 9]));
    module(&inst)
}

fn assert_malformed(w: &[u32], needle: &str) {
    match reflect(w) {
        Err(ReflectError::Malformed(msg)) => assert!(msg.contains(needle), "{msg:?}"),
        other => panic!("expected Malformed containing {needle:?}, got {other:?}"),
    }
}

#[test]
fn hand_built_push_constant_module_reflects() {
    let w = push_constant_module(vec![2], vec![]);
    let pc = reflect(&w).unwrap().push_constants.unwrap();
    assert_eq!(pc.size, 4);
    assert_eq!(pc.members, vec![member("", 0, 4, U32)]);
}

#[test]
fn runtime_array_in_push_constants_is_an_error() {
    let w = push_constant_module(vec![3], vec![(29, vec![3, 2])]);
    assert_malformed(&w, "runtime array");
}

#[test]
fn push_constant_member_without_offset_is_an_error() {
    // Member 1 has no Offset decoration.
    let w = push_constant_module(vec![2, 2], vec![]);
    assert_malformed(&w, "has no Offset");
}

#[test]
fn self_referencing_struct_is_an_error_not_a_stack_overflow() {
    // Struct %10's only member is %10 itself: invalid, but must not recurse forever.
    let w = push_constant_module(vec![10], vec![]);
    assert_malformed(&w, "nesting too deep");
}

#[test]
fn oversized_array_is_an_error_not_an_overflow() {
    // uint[0xffff_ffff] with ArrayStride 0xffff_ffff: 64-bit product, > u32::MAX.
    let extra = vec![(43, vec![2, 3, 0xffff_ffff]), (28, vec![4, 2, 3]), (71, vec![4, 6, 0xffff_ffff])];
    let w = push_constant_module(vec![4], extra);
    assert_malformed(&w, "does not fit in 32 bits");
}

/// A compute entry `%1 "m"` whose workgroup size is the `WorkgroupSize` built-in composite
/// `%20 = (%5, %6, 1)`: `%5` a uint spec constant `TILE` (SpecId 3, default 16), `%6` an int
/// spec constant (SpecId 1, default -2), plus a float `SCALE` (SpecId 2, 0.5) and a bool
/// (SpecId 4, true) that size nothing.
fn spec_module(extra: Vec<(u32, Vec<u32>)>) -> Vec<u32> {
    let mut entry = vec![5, 1];
    entry.extend(string("m"));
    let mut name_tile = vec![5];
    name_tile.extend(string("TILE"));
    let mut name_scale = vec![7];
    name_scale.extend(string("SCALE"));
    let mut inst = vec![
        (15, entry),
        (16, vec![1, 17, 1, 1, 1]),
        (5, name_tile),
        (5, name_scale),
        (71, vec![5, 1, 3]),
        (71, vec![6, 1, 1]),
        (71, vec![7, 1, 2]),
        (71, vec![8, 1, 4]),
        (71, vec![20, 11, 25]),
        (21, vec![2, 32, 0]),
        (21, vec![3, 32, 1]),
        (22, vec![4, 32]),
        (20, vec![9]),
        (23, vec![10, 2, 3]),
        (50, vec![2, 5, 16]),
        (50, vec![3, 6, (-2i32) as u32]),
        (50, vec![4, 7, 0.5f32.to_bits()]),
        (48, vec![9, 8]),
        (43, vec![2, 11, 1]),
        (51, vec![10, 20, 5, 6, 11]),
    ];
    inst.extend(extra);
    module(&inst)
}

#[test]
fn spec_constants_are_listed_by_id_with_names_types_and_defaults() {
    let iface = reflect(&spec_module(vec![])).unwrap();
    let u = SpecType::Int { width: 32, signed: false };
    let i = SpecType::Int { width: 32, signed: true };
    assert_eq!(
        iface.spec_constants,
        vec![
            SpecConstant { id: 1, name: String::new(), ty: i, default: u64::from((-2i32) as u32) },
            SpecConstant {
                id: 2,
                name: "SCALE".into(),
                ty: SpecType::Float { width: 32 },
                default: 0.5f32.to_bits().into()
            },
            SpecConstant { id: 3, name: "TILE".into(), ty: u, default: 16 },
            SpecConstant { id: 4, name: String::new(), ty: SpecType::Bool, default: 1 },
        ]
    );
    // The built-in composite wins over LocalSize 1 1 1; its x and y are spec constants.
    assert_eq!(iface.local_size, [16, (-2i32) as u32, 1]);
    assert_eq!(iface.local_size_spec, [Some(3), Some(1), None]);
    assert_eq!(iface.specialized_local_size(&[(3, 64), (1, 2), (2, 9)]), [64, 2, 1]);
}

#[test]
fn constants_sharing_a_spec_id_are_one_unless_their_types_differ() {
    // A second, unnamed uint constant %12 with SpecId 3 (what glslang emits for
    // `local_size_x_id = 3` beside `constant_id = 3`): one entry, TILE's name and default.
    let w = spec_module(vec![(71, vec![12, 1, 3]), (50, vec![2, 12, 7])]);
    let iface = reflect(&w).unwrap();
    let tile: Vec<_> = iface.spec_constants.iter().filter(|c| c.id == 3).collect();
    assert_eq!(tile.len(), 1);
    assert_eq!((tile[0].name.as_str(), tile[0].default), ("TILE", 16));
    // A float constant with SpecId 3 contradicts the uint one.
    let w = spec_module(vec![(71, vec![12, 1, 3]), (50, vec![4, 12, 7])]);
    assert_malformed(&w, "SpecId 3 is decorated on constants of two types");
}

#[test]
fn glslang_spec_constants_of_a_compiled_kernel_reflect() {
    // A kernel of this workspace compiled by glslang: its tile constants and its workgroup size
    // from `local_size_x_id`.
    let iface = reflect(&words(engine::kernels::nn::gemm::NN_GEMM_CONV[0].spirv)).unwrap();
    let names: Vec<&str> = iface.spec_constants.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["sg", "wg", "tm", "tn", "gx", "gy", "ns_blocks", "cb"]);
    assert_eq!(iface.spec_constants.iter().map(|c| c.id).collect::<Vec<_>>(), (0..8).collect::<Vec<u32>>());
    let wg = iface.spec_constants.iter().find(|c| c.name == "wg").expect("wg spec constant");
    assert_eq!((wg.id, wg.default), (1, 64));
    // glslang gives the size its own constant (default 1) with wg's SpecId: one specialization
    // sets both.
    assert_eq!(iface.local_size_spec, [Some(1), None, None]);
    assert_eq!(iface.local_size, [1, 1, 1]);
    assert_eq!(iface.specialized_local_size(&[(1, 96)]), [96, 1, 1]);
}

#[test]
fn texel_buffers_of_a_compiled_kernel_reflect_as_uniform_texel_buffers() {
    // `uniform textureBuffer In;` has no block: the variable names the binding.
    let iface = reflect(&words(engine::kernels::nn::gemm::NN_GEMM_CONV_FETCH[1].spirv)).unwrap();
    let kinds: Vec<(&str, &str, DescriptorKind)> =
        iface.bindings.iter().map(|b| (b.variable_name.as_str(), b.block_name.as_str(), b.kind.clone())).collect();
    use DescriptorKind::*;
    assert_eq!(
        kinds,
        [
            ("In", "", UniformTexelBuffer),
            ("InAct", "", UniformTexelBuffer),
            ("Packed", "", UniformTexelBuffer),
            ("", "Params", StorageBuffer),
            ("", "Out", StorageBuffer),
        ]
    );
}

/// xorshift64*: deterministic, dependency-free randomness for the fuzz test.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
    fn word(&mut self) -> u32 {
        // Mostly plausible values (small ids, opcodes with small word counts),
        // because fully random words die at the first instruction.
        match self.below(4) {
            0 => self.next() as u32,
            1 => self.below(200) as u32,
            2 => ((self.below(8) as u32) << 16) | self.below(80) as u32,
            _ => 0,
        }
    }
}

#[test]
fn corrupted_input_never_panics() {
    let fixtures = [words(BASIC), words(BUFFER_BLOCK), words(LOCAL_SIZE_ID)];
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);

    for w in &fixtures {
        for len in 0..=w.len() {
            let _ = reflect(&w[..len]);
        }
    }
    let mut results = [0usize; 2];
    for _ in 0..20_000 {
        let mut w = fixtures[rng.below(fixtures.len())].clone();
        for _ in 0..=rng.below(6) {
            let at = rng.below(w.len());
            w[at] = rng.word();
        }
        if rng.below(4) == 0 {
            w.truncate(rng.below(w.len() + 1));
        }
        results[reflect(&w).is_ok() as usize] += 1;
    }
    for _ in 0..5_000 {
        let len = rng.below(64);
        let mut w: Vec<u32> = (0..len).map(|_| rng.word()).collect();
        if let Some(first) = w.first_mut() {
            *first = SPIRV_MAGIC;
        }
        let _ = reflect(&w);
        let bytes: Vec<u8> = (0..rng.below(64)).map(|_| rng.next() as u8).collect();
        let _ = words_from_bytes(&bytes);
    }
    // Both outcomes must occur, or the mutations are not exercising the parser.
    assert!(results[0] > 0 && results[1] > 0, "{results:?}");
}
