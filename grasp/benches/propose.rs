//! Proposals plus the normal filter for one object of a generated scene (object cloud and
//! scene cloud at realistic sizes, sampled from the ground-truth meshes with noise).

#[path = "../examples/support/mod.rs"]
mod support;

use criterion::{Criterion, criterion_group, criterion_main};
use grasp::{FilterConfig, ProposalConfig, normal_filter, propose};
use scenes::Catalogue;
use scenes::catalogue::Graspability;
use scenes::generate::SceneGenConfig;
use scenes::presets::Preset;

fn bench_propose(c: &mut Criterion) {
    let catalogue = Catalogue::standard();
    let scenes = Preset::Quick
        .generate(7, &SceneGenConfig::default(), &catalogue)
        .expect("scenes");
    // Table spacing 3.5 mm brings the scene cloud to ~100k points.
    let noise = support::CloudNoise {
        table_spacing_m: 0.0035,
        ..support::CloudNoise::default()
    };
    let (objects, scene_points) = support::scene_clouds(&scenes[0], &catalogue, &noise, 7);
    // The graspable object with the most points.
    let obj = objects
        .iter()
        .filter(|o| {
            catalogue
                .get(&o.type_name)
                .is_some_and(|t| t.graspability == Graspability::Graspable)
        })
        .max_by_key(|o| o.object.len())
        .expect("a graspable object");
    eprintln!(
        "object {:?}: {} points; scene: {} points; rayon threads: {}",
        obj.type_name,
        obj.object.len(),
        scene_points.len(),
        rayon::current_num_threads()
    );
    let pcfg = ProposalConfig::default();
    let fcfg = FilterConfig::default();
    // Process CPU time per call (all threads), which a loaded machine inflates less than
    // wall time: /proc/self/stat utime + stime, in clock ticks of 10 ms.
    if let Some(start) = cpu_ticks() {
        let n = 10;
        let wall = std::time::Instant::now();
        for _ in 0..n {
            let props = propose(&obj.object, &scene_points, &obj.object_box, 1, &pcfg, 3)
                .expect("proposals");
            normal_filter(&props.grasps, &obj.object.points, &obj.object, &fcfg).expect("filter");
        }
        if let Some(end) = cpu_ticks() {
            eprintln!(
                "propose+filter: {:.1} ms CPU per call (all threads), {:.1} ms wall per call",
                (end - start) as f64 * 10.0 / n as f64,
                wall.elapsed().as_secs_f64() * 1e3 / n as f64
            );
        }
    }
    c.bench_function("propose+filter/one object", |b| {
        b.iter(|| {
            let props = propose(&obj.object, &scene_points, &obj.object_box, 1, &pcfg, 3)
                .expect("proposals");
            normal_filter(&props.grasps, &obj.object.points, &obj.object, &fcfg).expect("filter")
        })
    });
    let props =
        propose(&obj.object, &scene_points, &obj.object_box, 1, &pcfg, 3).expect("proposals");
    c.bench_function("filter only/one object", |b| {
        b.iter(|| {
            normal_filter(&props.grasps, &obj.object.points, &obj.object, &fcfg).expect("filter")
        })
    });
}

/// utime + stime of this process in clock ticks (Linux only).
fn cpu_ticks() -> Option<u64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the ")" that closes the command name; utime and stime are fields 14, 15.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    Some(fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?)
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench_propose
}
criterion_main!(benches);
