//! `outcore generate`: reproducible, real triangles, and a scene that preprocesses.

use outcore_tests::{outcore, scratch};

#[test]
fn generated_scenes_are_reproducible_and_preprocess() {
    let dir = scratch("generate");
    let gen = |name: &str, seed: &str| {
        let scene = dir.join(name);
        let r = outcore(&[
            "generate",
            "--triangles",
            "150000",
            "--seed",
            seed,
            "--out",
            scene.to_str().unwrap(),
        ]);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        scene
    };
    let (a, b, c) = (gen("a.json", "4"), gen("b.json", "4"), gen("c.json", "5"));
    let read_models = |scene: &std::path::Path| {
        let dir = scene.with_file_name(format!(
            "{}-models",
            scene.file_stem().unwrap().to_string_lossy()
        ));
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        files
            .iter()
            .map(|f| std::fs::read(f).unwrap())
            .collect::<Vec<_>>()
    };
    assert_eq!(read_models(&a), read_models(&b), "same seed, same bytes");
    assert_ne!(
        read_models(&a),
        read_models(&c),
        "another seed, another scene"
    );
    let faces: usize = read_models(&a)
        .iter()
        .map(|f| {
            f.split(|&b| b == b'\n')
                .filter(|l| l.starts_with(b"f "))
                .count()
        })
        .sum();
    assert!(faces >= 150_000, "{faces} real triangles");
    let again = outcore(&[
        "generate",
        "--triangles",
        "1000",
        "--out",
        a.to_str().unwrap(),
    ]);
    assert_eq!(again.status.code(), Some(1), "no overwrite without --force");
    let out = dir.join("static");
    let r = outcore(&[
        "preprocess",
        a.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--chunk-mb",
        "4",
    ]);
    let log = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{log}");
    assert!(log.contains(&format!("{faces} triangles")), "{log}");
    assert!(log.contains("8 lights"), "four quad lights: {log}");
}
