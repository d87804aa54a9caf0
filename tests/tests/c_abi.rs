//! The kernel ABI from C: `kernel-api/include/outcore_kernel.h` agrees with
//! `kernel-api/src/abi.rs` (every struct's size, alignment and field offsets, every constant,
//! the layout hash), and a plugin written in C against that header alone
//! (`tests/fixtures/c-plugin/double.c`) runs in a pipeline, its declared counter reaching the
//! statistics and its result the run report.
//!
//! Both tests need a C compiler (`$CC`, else `cc`). CI (CI=true) must have one; elsewhere a
//! missing compiler makes the tests say they did not run.
#![cfg(unix)]

use outcore_kernel_api::abi::*;
use outcore_runtime::{Engine, Pipeline, RunOptions};
use outcore_tests::{scratch, target_dir, workspace_root, write_json};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::mem::{align_of, offset_of, size_of};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The C compiler command (`$CC` split at spaces, so `ccache gcc` works, else `cc`), or
/// `None` when it does not run; under CI=true that fails the test.
fn c_compiler() -> Option<Vec<String>> {
    let cc: Vec<String> = std::env::var("CC")
        .ok()
        .map(|v| v.split_whitespace().map(str::to_owned).collect::<Vec<_>>())
        .filter(|words| !words.is_empty())
        .unwrap_or_else(|| vec!["cc".to_owned()]);
    let runs = Command::new(&cc[0])
        .args(&cc[1..])
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !runs {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI=true but no C compiler ({}): install one or set CC",
            cc.join(" ")
        );
        eprintln!(
            "no C compiler ({}): the C ABI test did not run (install gcc or set CC)",
            cc.join(" ")
        );
        return None;
    }
    Some(cc)
}

fn fixture(name: &str) -> PathBuf {
    workspace_root()
        .join("tests")
        .join("fixtures")
        .join("c-plugin")
        .join(name)
}

/// Compiles `source` as strict C99 against the ABI header into `output`.
fn compile(cc: &[String], extra: &[&str], source: &Path, output: &Path) {
    let include = workspace_root().join("kernel-api").join("include");
    let out = Command::new(&cc[0])
        .args(&cc[1..])
        .args(["-std=c99", "-Wall", "-Wextra", "-Werror"])
        .args(extra)
        .arg("-I")
        .arg(&include)
        .arg(source)
        .arg("-o")
        .arg(output)
        .output()
        .unwrap_or_else(|e| panic!("run {}: {e}", cc.join(" ")));
    assert!(
        out.status.success(),
        "{} failed on {}:\n{}{}",
        cc.join(" "),
        source.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Inserts `struct NAME` -> `"SIZE ALIGN"` and `field NAME.FIELD` -> `"OFFSET"` for each
/// struct, as the Rust compiler lays them out.
macro_rules! layouts {
    ($map:ident; $($ty:ident { $($field:ident),* $(,)? }),* $(,)?) => {
        $(
            $map.insert(
                format!("struct {}", stringify!($ty)),
                format!("{} {}", size_of::<$ty>(), align_of::<$ty>()),
            );
            $(
                $map.insert(
                    format!("field {}.{}", stringify!($ty), stringify!($field)),
                    offset_of!($ty, $field).to_string(),
                );
            )*
        )*
    };
}

/// Inserts `const NAME` -> the constant's value in decimal.
macro_rules! constants {
    ($map:ident; $($name:ident),* $(,)?) => {
        $( $map.insert(format!("const {}", stringify!($name)), $name.to_string()); )*
    };
}

/// What `layout_check.c` must print, from the Rust definitions.
fn rust_values() -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    layouts![m;
        DataRef { ptr, location, device, size },
        ErrorBuf { ptr, cap, len },
        PortInfo { name, item_size, bounded, max_per_input },
        GpuProgram { wgsl, wgsl_len, params, params_len, max_outputs, workgroup_size, reserved },
        KernelInfo {
            input_item_size, port_count, ports, processors, preferred, min_batch_cpu,
            min_batch_gpu, max_batch_cpu, max_batch_gpu, flags, reserved, host_memory_bytes, gpu,
            counter_count, reserved_counters, counters
        },
        CounterInfo { name, rule, port },
        OutOfCoreInfo { parameter, value, host_memory_bytes, spill_bytes_per_unit },
        InitArgs {
            config_json, config_len, application_json, application_len, name, name_len,
            parameters_json, parameters_len
        },
        ResultWriter { ctx, put },
        TaskDesc {
            task_id, processor_kind, processor_index, chunk, pump, items, item_count, static_data
        },
        OutputWriter {
            ctx, reserve, unreserve, source_state, reserved, progress_done, progress_total
        },
        KernelRoot {
            abi_version, reserved, layout_hash, init, queue_filter, execute, post_filter, finish,
            drop_state, out_of_core
        },
    ];
    constants![m;
        ABI_VERSION, LAYOUT_HASH, NO_STATIC_DATA, DISCARD, MAX_PORTS, PORT_NAME_LEN,
        MAX_COUNTERS, COUNTER_NAME_LEN, COUNT_INPUT_ITEMS, COUNT_PORT_ITEMS, COUNT_INPUT_LESS_PORT,
        LOCATION_CPU, LOCATION_GPU, STATUS_OK, STATUS_ERROR, STATUS_PANIC,
        PROCESSOR_CPU, PROCESSOR_GPU, PREFER_NONE, PREFER_CPU, PREFER_GPU,
        FLAG_SOURCE, FLAG_SERIAL, SOURCE_MORE, SOURCE_DONE, SOURCE_WAIT,
    ];
    let symbol = ROOT_SYMBOL
        .strip_suffix(b"\0")
        .expect("NUL-terminated ROOT_SYMBOL");
    m.insert(
        "const ROOT_SYMBOL".into(),
        std::str::from_utf8(symbol).unwrap().to_owned(),
    );
    // The C program's own run of abi.rs's hash over the header's layout.
    m.insert("computed LAYOUT_HASH".into(), LAYOUT_HASH.to_string());
    m
}

/// The top-level `pub const` names of abi.rs, and its `pub struct`s with their `pub` fields,
/// read from the source: so a declaration added there and not to this test (and the header)
/// fails it.
fn declared_in_abi_rs() -> (Vec<String>, Vec<(String, Vec<String>)>) {
    let path = workspace_root().join("kernel-api/src/abi.rs");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut consts = Vec::new();
    let mut structs: Vec<(String, Vec<String>)> = Vec::new();
    let mut in_struct = false;
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix("pub const ") {
            consts.push(rest.split(':').next().unwrap().trim().to_owned());
        } else if let Some(rest) = line.strip_prefix("pub struct ") {
            let name = rest
                .split(|c: char| !c.is_alphanumeric() && c != '_')
                .next()
                .unwrap();
            structs.push((name.to_owned(), Vec::new()));
            in_struct = rest.trim_end().ends_with('{');
        } else if line == "}" {
            in_struct = false;
        } else if in_struct {
            if let Some(rest) = line.strip_prefix("    pub ") {
                let field = rest.split(':').next().unwrap().trim().to_owned();
                structs.last_mut().unwrap().1.push(field);
            }
        }
    }
    assert!(
        consts.len() > 10 && structs.len() > 5,
        "could not read {}",
        path.display()
    );
    (consts, structs)
}

#[test]
fn the_c_header_agrees_with_abi_rs() {
    let Some(cc) = c_compiler() else { return };
    let dir = scratch("c-abi-layout");
    let exe = dir.join("layout_check");
    compile(&cc, &[], &fixture("layout_check.c"), &exe);
    let out = Command::new(&exe).output().expect("run layout_check");
    assert!(out.status.success(), "layout_check failed: {out:?}");
    let text = String::from_utf8(out.stdout).expect("UTF-8 output");

    // `KIND NAME VALUE...`: the key is the first two words, the value the rest.
    let mut printed = BTreeMap::new();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let mut words = line.splitn(3, ' ');
        let (Some(kind), Some(name), Some(value)) = (words.next(), words.next(), words.next())
        else {
            panic!("malformed line {line:?} from layout_check");
        };
        let key = format!("{kind} {name}");
        let previous = printed.insert(key.clone(), value.trim().to_owned());
        assert!(previous.is_none(), "layout_check printed {key} twice");
    }

    let expected = rust_values();
    let mut problems = Vec::new();
    for (key, want) in &expected {
        match printed.get(key) {
            Some(got) if got == want => {}
            Some(got) => problems.push(format!("{key}: the header gives {got}, abi.rs {want}")),
            None => problems.push(format!("{key}: not printed by layout_check.c")),
        }
    }
    for key in printed.keys().filter(|k| !expected.contains_key(*k)) {
        problems.push(format!(
            "{key}: printed by layout_check.c but unknown to this test"
        ));
    }
    let (consts, structs) = declared_in_abi_rs();
    for name in consts {
        if !expected.contains_key(&format!("const {name}")) {
            problems.push(format!("abi.rs declares {name}, which the header lacks"));
        }
    }
    for (name, fields) in structs {
        if !expected.contains_key(&format!("struct {name}")) {
            problems.push(format!(
                "abi.rs declares struct {name}, which the header lacks"
            ));
        }
        for field in fields {
            if !expected.contains_key(&format!("field {name}.{field}")) {
                problems.push(format!(
                    "abi.rs declares {name}.{field}, which the header lacks"
                ));
            }
        }
    }
    assert!(
        problems.is_empty(),
        "kernel-api/include/outcore_kernel.h disagrees with kernel-api/src/abi.rs:\n{}",
        problems.join("\n")
    );
}

fn c_pipeline(dir: &Path, count: u64, double_config: Value) -> PathBuf {
    write_json(
        dir,
        "pipeline.json",
        &json!({
            "processors": {"cpu_threads": 2, "gpus": 0},
            // The C plugin is found by its bare name in the scratch directory, the
            // fixture relay next to the other plugins.
            "plugin_path": [dir, target_dir()],
            "kernels": [
                {"name": "src", "plugin": "fixture_relay",
                 "config": {"mode": "source", "count": count, "batch": 10}},
                {"name": "double", "plugin": "c_double", "config": double_config},
                {"name": "sink", "plugin": "fixture_relay", "config": {"mode": "sink"}}
            ],
            "edges": [{"from": "src.out", "to": "double"}, {"from": "double.out", "to": "sink"}]
        }),
    )
}

#[test]
fn a_kernel_written_in_c_runs_in_a_pipeline() {
    let Some(cc) = c_compiler() else { return };
    let dir = scratch("c-abi-plugin");
    let library = dir.join(outcore_runtime::plugin::library_file_name("c_double"));
    compile(&cc, &["-shared", "-fPIC"], &fixture("double.c"), &library);

    // The source emits 0..count; the C kernel doubles each item and drops the zero (by
    // giving its reserved slot back), so the sink sees count - 1 items summing to
    // 2 * (0 + 1 + ... + count - 1). Its counter "doubled" is what it emitted on port 0, and
    // its result "c_double" the input items it saw, as 8 little-endian bytes.
    let count = 1000u64;
    let path = c_pipeline(&dir, count, json!({}));
    let pipeline = Pipeline::load(&path, &[]).unwrap();
    let report = Engine::build(pipeline)
        .unwrap()
        .run(RunOptions::default())
        .unwrap();
    let kernels = &report.stats.to_json()["kernels"];
    let double = &kernels["double"];
    assert_eq!(
        double["report"],
        json!({"items": count, "emitted": count - 1}),
        "{double}"
    );
    assert_eq!(double["cpu"]["items_in"], count, "{double}");
    assert_eq!(double["ports"]["out"], count - 1, "{double}");
    assert_eq!(double["counters"]["doubled"], count - 1, "{double}");
    assert_eq!(
        report.stats.to_json()["counters"]["doubled"],
        count - 1,
        "{}",
        report.stats.to_json()["counters"]
    );
    assert_eq!(
        report.results.get("c_double").map(Vec::as_slice),
        Some(&count.to_le_bytes()[..]),
        "results: {:?}",
        report.results.keys().collect::<Vec<_>>()
    );
    let sink = &kernels["sink"]["report"];
    assert_eq!(sink["items"], count - 1, "{sink}");
    assert_eq!(sink["sum"], count * (count - 1), "{sink}");

    // An error in a C entry point reaches the host through the ErrorBuf.
    let path = c_pipeline(&dir, count, json!({"factor": 3}));
    let pipeline = Pipeline::load(&path, &[]).unwrap();
    let error = Engine::build(pipeline)
        .err()
        .expect("init refuses a configuration")
        .to_string();
    assert!(
        error.contains("kernel \"double\"") && error.contains("double takes no configuration"),
        "{error}"
    );
}
