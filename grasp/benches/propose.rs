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
    let (objects, scene_points) =
        support::scene_clouds(&scenes[0], &catalogue, &support::CloudNoise::default(), 7);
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

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench_propose
}
criterion_main!(benches);
