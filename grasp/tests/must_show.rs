//! The "must show" checks on synthetic boxes and cylinders resting on a table.

mod fixtures;

use fixtures::*;
use glam::Vec3;
use grasp::analytic::{grasp_force_closure_on_mesh, mesh_contacts};
use grasp::io::{NpyFloat, read_npy, read_text, write_npy, write_text};
use grasp::{
    FilterConfig, GraspIoError, GripperGeometry, PointCloud, ProposalConfig, ProposalError,
    normal_filter, propose,
};

const SPACING_M: f32 = 0.002;

fn scene_with(objects: &[&PointCloud]) -> Vec<Vec3> {
    let mut scene = table_points((0.2, 0.6), (-0.2, 0.2), 0.004);
    for o in objects {
        scene.extend_from_slice(&o.points);
    }
    scene
}

fn angle_deg(a: Vec3, b: Vec3) -> f32 {
    a.normalize()
        .dot(b.normalize())
        .abs()
        .clamp(0.0, 1.0)
        .acos()
        .to_degrees()
}

#[test]
fn box_proposals_include_the_face_to_face_grasps() {
    let centre = Vec3::new(0.4, 0.0, 0.04);
    let half = Vec3::new(0.03, 0.02, 0.04);
    let obj = box_cloud(centre, half, SPACING_M);
    let scene = scene_with(&[&obj]);
    let props =
        propose(&obj, &scene, &aabb(&obj), 1, &ProposalConfig::default(), 7).expect("proposals");
    assert!(!props.grasps.is_empty());
    let mesh = box_mesh(centre, half);
    // The two antipodal families: closing along x (6 cm apart) and along y (4 cm apart), with
    // the closing line through the box's vertical axis.
    for (axis, separation) in [(Vec3::X, 0.06), (Vec3::Y, 0.04)] {
        let found = props.grasps.iter().find(|g| {
            let off_axis = (g.translation - centre).truncate()
                - (g.translation - centre)
                    .truncate()
                    .dot(g.closing().truncate())
                    * g.closing().truncate();
            angle_deg(g.closing(), axis) < 12.0
                && off_axis.length() < 0.012
                && (g.width_m - separation).abs() < 0.02
        });
        let g = found.unwrap_or_else(|| {
            panic!(
                "no antipodal grasp closing along {axis:?}: {:#?}",
                props.stats
            )
        });
        assert!(grasp_force_closure_on_mesh(&mesh, g, 0.3), "{g:?}");
    }
    // Every proposal fits the stroke and is sorted.
    assert!(props.grasps.iter().all(|g| g.width_m <= 0.085));
    assert!(props.grasps.windows(2).all(|w| w[0].score >= w[1].score));
}

#[test]
fn cylinder_proposals_include_grasps_through_the_axis() {
    let base = Vec3::new(0.45, 0.05, 0.0);
    let (radius, height) = (0.03, 0.10);
    let obj = cylinder_cloud(base, radius, height, SPACING_M);
    let scene = scene_with(&[&obj]);
    let props =
        propose(&obj, &scene, &aabb(&obj), 2, &ProposalConfig::default(), 11).expect("proposals");
    let mesh = cylinder_mesh(base, radius, height);
    let through_axis: Vec<_> = props
        .grasps
        .iter()
        .filter(|g| {
            // Closing line horizontal and passing within 5 mm of the axis.
            let y = g.closing();
            let rel = (g.translation - base).truncate();
            let yh = y.truncate();
            let perp = if yh.length() > 1e-3 {
                rel.perp_dot(yh.normalize()).abs()
            } else {
                f32::INFINITY
            };
            y.z.abs() < 0.2 && perp < 0.005
        })
        .collect();
    assert!(!through_axis.is_empty(), "{:#?}", props.stats);
    let closing = through_axis
        .iter()
        .filter(|g| grasp_force_closure_on_mesh(&mesh, g, 0.3))
        .count();
    assert!(closing >= 1, "{closing} of {} close", through_axis.len());
    for g in &through_axis {
        assert!(
            (g.width_m - 2.0 * radius).abs() < 0.02,
            "width {}",
            g.width_m
        );
    }
}

#[test]
fn a_gripper_that_would_hit_a_neighbour_is_rejected() {
    let centre = Vec3::new(0.4, 0.0, 0.04);
    let half = Vec3::new(0.03, 0.015, 0.04);
    let obj = box_cloud(centre, half, SPACING_M);
    // A neighbour 1 cm beyond the +y face: a finger closing along y (5 mm clearance, 8 mm
    // thick) reaches 13 mm past the face and would hit it.
    let n_half = Vec3::new(0.03, 0.02, 0.04);
    let neighbour = box_cloud(
        centre + Vec3::new(0.0, 0.015 + 0.01 + 0.02, 0.0),
        n_half,
        SPACING_M,
    );
    let cfg = ProposalConfig::default();
    let along_y = |gs: &[grasp::Grasp]| {
        gs.iter()
            .filter(|g| {
                angle_deg(g.closing(), Vec3::Y) < 15.0 && angle_deg(g.approach(), Vec3::Z) < 20.0
            })
            .count()
    };
    let alone = propose(&obj, &scene_with(&[&obj]), &aabb(&obj), 1, &cfg, 3).unwrap();
    assert!(
        along_y(&alone.grasps) > 0,
        "without the neighbour a y-closing grasp exists"
    );
    let crowded = propose(
        &obj,
        &scene_with(&[&obj, &neighbour]),
        &aabb(&obj),
        1,
        &cfg,
        3,
    )
    .unwrap();
    assert!(crowded.stats.collision > alone.stats.collision);
    assert_eq!(
        along_y(&crowded.grasps),
        0,
        "y-closing top-down grasps must collide"
    );
    // Independent check on the raw (2 mm) neighbour points: no kept proposal reaches deeper
    // into the neighbour than the 5 mm scene voxel (a voxel's representative may miss a
    // thinner sliver; the generator sees only the voxelised scene).
    let geometry = GripperGeometry::ROBOTIQ_2F85;
    let voxel = cfg.scene_voxel_m;
    for g in &crowded.grasps {
        let v = geometry.volumes(g.width_m, g.depth_m);
        let depth = neighbour
            .points
            .iter()
            .map(|p| g.to_grasp_frame(*p))
            .flat_map(|q| {
                v.boxes()
                    .map(|b| (b.half_extents_m - (q - b.centre_grasp).abs()).min_element())
            })
            .fold(0.0f32, f32::max);
        assert!(
            depth <= voxel,
            "{:.1} mm into the neighbour: {g:?}",
            depth * 1e3
        );
    }
}

#[test]
fn a_grasp_across_a_box_corner_fails_the_filter_and_the_analytic_check() {
    let centre = Vec3::new(0.4, 0.0, 0.04);
    let half = Vec3::new(0.03, 0.03, 0.04);
    let obj = box_cloud(centre, half, SPACING_M);
    let mesh = box_mesh(centre, half);
    let normals = obj.normals.clone().unwrap();
    let corner = centre + Vec3::new(half.x, half.y, 0.0);
    // Closing line at 45 degrees through a point 1 cm inside the vertical edge: it meets the
    // +x and +y faces, each at 45 degrees to the line.
    let across = top_down_grasp(
        corner - Vec3::new(0.01, 0.01, 0.0),
        Vec3::new(1.0, -1.0, 0.0),
        0.04,
    );
    let aligned = top_down_grasp(centre, Vec3::X, 0.07);
    // A threshold of 50 degrees, inside the two friction cones of mu = 0.5 (2 atan 0.5 = 53
    // degrees). The default, 90 degrees from the sweep on rendered normals, is looser: this
    // corner grasp sits on its edge.
    let cfg = FilterConfig {
        theta_thre_rad: 50f32.to_radians(),
        ..FilterConfig::default()
    };
    let out = normal_filter(&[across, aligned], &obj.points, normals.as_slice(), &cfg).unwrap();
    let v = out.verdicts[0];
    let sum = v.angle_sum_rad.expect("contacts").to_degrees();
    assert!((sum - 90.0).abs() < 8.0, "angle sum {sum}");
    assert!(!v.feasible);
    assert!(out.verdicts[1].feasible);
    assert!(out.verdicts[1].angle_sum_rad.unwrap().to_degrees() < 5.0);
    assert_eq!(out.selection.index(), Some(1));
    let [a, b] = mesh_contacts(&mesh, &across).expect("contacts on the mesh");
    assert!(!grasp::force_closure(&a, &b, 0.5));
    assert!(grasp_force_closure_on_mesh(&mesh, &aligned, 0.5));
    // Only the corner grasp offered: the fallback still picks it, flagged as a fallback.
    let only = normal_filter(&[across], &obj.points, normals.as_slice(), &cfg).unwrap();
    assert!(matches!(
        only.selection,
        grasp::Selection::Fallback { index: 0, .. }
    ));
}

#[test]
fn the_same_seed_gives_the_same_proposals_for_any_thread_count() {
    let obj = cylinder_cloud(Vec3::new(0.45, 0.05, 0.0), 0.025, 0.08, SPACING_M);
    let scene = scene_with(&[&obj]);
    let cfg = ProposalConfig::default();
    let run = |threads: usize, seed: u64| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| propose(&obj, &scene, &aabb(&obj), 5, &cfg, seed).unwrap())
    };
    let bits = |p: &grasp::Proposals| -> Vec<u32> {
        p.grasps
            .iter()
            .flat_map(|g| g.to_row())
            .map(f32::to_bits)
            .collect()
    };
    let a = run(1, 42);
    let b = run(3, 42);
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(a.stats, b.stats);
    assert_ne!(bits(&a), bits(&run(2, 43)));
    // The generator never reads normals: dropping or scrambling them changes nothing.
    let mut scrambled = obj.clone();
    scrambled.normals = Some(vec![Vec3::X; obj.len()]);
    let mut bare = obj.clone();
    bare.normals = None;
    for o in [&scrambled, &bare] {
        let p = propose(o, &scene, &aabb(o), 5, &cfg, 42).unwrap();
        assert_eq!(bits(&p), bits(&a));
    }
}

#[test]
fn empty_tiny_and_bad_clouds_give_no_proposal_with_a_reason() {
    let scene = table_points((0.2, 0.6), (-0.2, 0.2), 0.004);
    let cfg = ProposalConfig::default();
    let empty = PointCloud::default();
    let bx = grasp::Aabb {
        min: Vec3::ZERO,
        max: Vec3::ONE,
    };
    assert_eq!(
        propose(&empty, &scene, &bx, 1, &cfg, 0),
        Err(ProposalError::EmptyObjectCloud)
    );
    let tiny = PointCloud::from_points(vec![Vec3::new(0.4, 0.0, 0.02); 5]);
    let err = propose(&tiny, &scene, &bx, 1, &cfg, 0).unwrap_err();
    assert!(
        matches!(err, ProposalError::TooFewObjectPoints { got: 1, need: 20 }),
        "{err}"
    );
    assert!(err.to_string().contains("no proposal"));
    let mut nan = box_cloud(Vec3::new(0.4, 0.0, 0.04), Vec3::splat(0.02), 0.004);
    nan.points[3].y = f32::NAN;
    assert_eq!(
        propose(&nan, &scene, &bx, 1, &cfg, 0),
        Err(ProposalError::NonFinitePoint {
            cloud: "object",
            index: 3
        })
    );
    // A gripper with a 2 cm stroke on a 6 x 4 x 8 cm box: every candidate is too wide (even
    // across an edge, the 22 mm pad height spans at least 22 mm of a right-angled wedge).
    let wide = box_cloud(
        Vec3::new(0.4, 0.0, 0.04),
        Vec3::new(0.03, 0.02, 0.04),
        0.004,
    );
    let mut small = cfg.clone();
    small.gripper.max_width_m = 0.02;
    match propose(&wide, &scene_with(&[&wide]), &aabb(&wide), 1, &small, 0) {
        Err(ProposalError::NoValidCandidate(stats)) => assert!(stats.too_wide > 0, "{stats:?}"),
        other => panic!("expected NoValidCandidate, got {other:?}"),
    }
    // Box outside the cloud: nothing left after the crop.
    let far = grasp::Aabb {
        min: Vec3::splat(5.0),
        max: Vec3::splat(6.0),
    };
    let obj = box_cloud(Vec3::new(0.4, 0.0, 0.04), Vec3::splat(0.02), 0.004);
    assert!(matches!(
        propose(&obj, &scene, &far, 1, &cfg, 0),
        Err(ProposalError::TooFewObjectPoints { got: 0, .. })
    ));
}

fn some_grasps() -> Vec<grasp::Grasp> {
    let obj = box_cloud(
        Vec3::new(0.4, 0.0, 0.04),
        Vec3::new(0.03, 0.02, 0.04),
        0.003,
    );
    let scene = scene_with(&[&obj]);
    propose(&obj, &scene, &aabb(&obj), 9, &ProposalConfig::default(), 1)
        .unwrap()
        .grasps
}

#[test]
fn graspnet_io_round_trips_bit_exactly() {
    let grasps = some_grasps();
    assert!(grasps.len() > 5);
    let dir = tempfile::tempdir().unwrap();
    let bits = |gs: &[grasp::Grasp]| -> Vec<u32> {
        gs.iter()
            .flat_map(|g| g.to_row())
            .map(f32::to_bits)
            .collect()
    };
    for dtype in [NpyFloat::F32, NpyFloat::F64] {
        let path = dir.path().join(format!("gg_{dtype:?}.npy"));
        write_npy(&path, &grasps, dtype).unwrap();
        assert_eq!(bits(&read_npy(&path).unwrap()), bits(&grasps));
        assert_eq!(bits(&grasp::read_grasps(&path).unwrap()), bits(&grasps));
    }
    let path = dir.path().join("gg.txt");
    write_text(&path, &grasps).unwrap();
    assert_eq!(bits(&read_text(&path).unwrap()), bits(&grasps));
    // Empty groups round-trip too.
    let path = dir.path().join("empty.npy");
    write_npy(&path, &[], NpyFloat::F32).unwrap();
    assert!(read_npy(&path).unwrap().is_empty());
}

#[test]
fn malformed_graspgroup_files_are_refused_naming_the_row() {
    let grasps = some_grasps();
    let dir = tempfile::tempdir().unwrap();
    let good: Vec<String> = grasps[..3]
        .iter()
        .map(|g| {
            g.to_row()
                .iter()
                .map(|v| format!("{v:?}"))
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect();
    let check = |name: &str, lines: Vec<String>, row: usize, needle: &str| {
        let path = dir.path().join(name);
        std::fs::write(&path, lines.join("\n")).unwrap();
        let err = read_text(&path).unwrap_err();
        let msg = err.to_string();
        assert!(
            matches!(err, GraspIoError::Row { row: r, .. } if r == row),
            "{msg}"
        );
        assert!(
            msg.contains(name) && msg.contains(&format!("row {row}")) && msg.contains(needle),
            "{msg}"
        );
    };
    let mut short = good.clone();
    short[1] = short[1].rsplit_once(' ').unwrap().0.to_string();
    check("short.txt", short, 1, "16 values");
    let mut nan = good.clone();
    nan[2] = nan[2].replacen("0.022", "NaN", 1);
    check("nan.txt", nan, 2, "not finite");
    let mut skew = good.clone();
    let mut row = grasps[0].to_row();
    row[4] *= 1.2;
    skew[0] = row
        .iter()
        .map(|v| format!("{v:?}"))
        .collect::<Vec<_>>()
        .join(" ");
    check("skew.txt", skew, 0, "orthonormal");
    // A .npy with 16 columns.
    let path = dir.path().join("cols16.npy");
    {
        use npyz::WriterBuilder;
        let mut f = std::fs::File::create(&path).unwrap();
        let mut w = npyz::WriteOptions::<f32>::new()
            .default_dtype()
            .shape(&[2, 16])
            .writer(&mut f)
            .begin_nd()
            .unwrap();
        w.extend(vec![0.0f32; 32]).unwrap();
        w.finish().unwrap();
    }
    let msg = read_npy(&path).unwrap_err().to_string();
    assert!(
        msg.contains("cols16.npy") && msg.contains("row 0") && msg.contains("16 values"),
        "{msg}"
    );
    // A .npy whose second row is NaN.
    let mut bad = grasps[..2].to_vec();
    bad[1].translation.x = f32::NAN;
    let path = dir.path().join("nan.npy");
    write_npy(&path, &bad, NpyFloat::F32).unwrap();
    let msg = read_npy(&path).unwrap_err().to_string();
    assert!(msg.contains("row 1") && msg.contains("value 13"), "{msg}");
}
