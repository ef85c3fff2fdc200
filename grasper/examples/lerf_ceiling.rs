//! The ceiling of LERF's supervision: on each eval view, for every visible object, the highest
//! relevance that the patch encoder's own target (the crop pyramid, not a field) reaches on the
//! object's pixels, per pyramid level; beside it the same for the SAM + CLIP map (`ours`'s
//! targets). A field distilled from these targets cannot be expected to exceed them.
//!
//! `cargo run --release -p grasper --example lerf_ceiling -- PRESET SCENE W H IDEAL(0|1) SEED`

use grasper::eval::{patch_features, perceive};
use grasper::fixtures::{Fidelity, capture_with_models};
use grasper::query::{canonical_embeddings, encode_query, relevance};
use perception::embed::cosine;
use perception::{NO_MASK, SceneContext};
use scenes::camera::ViewRole;
use scenes::catalogue::Catalogue;
use scenes::frame::Frame;
use scenes::presets::Preset;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let get = |i: usize, d: &str| a.get(i).cloned().unwrap_or_else(|| d.to_owned());
    let preset = Preset::from_name(&get(0, "smoke"))?;
    let scene_i: usize = get(1, "0").parse()?;
    let (w, h): (u32, u32) = (get(2, "320").parse()?, get(3, "240").parse()?);
    let fidelity = if get(4, "0") == "1" {
        Fidelity::Ideal
    } else {
        Fidelity::Realistic
    };
    let seed: u64 = get(5, "0").parse()?;
    let catalogue = Catalogue::standard();
    let (scene, frames, models) =
        capture_with_models(preset, scene_i, seed, (w, h), fidelity, &catalogue)?;
    let ctx = SceneContext::from_scene(scene_i as u64, &scene, models.text.vocabulary())?;
    let evals: Vec<&Frame> = frames
        .iter()
        .filter(|f| f.camera.role == ViewRole::Eval)
        .collect();
    let patches = patch_features(&evals, &ctx, &models)?;
    let outs = perceive(&evals, &ctx, &models)?;
    let canonical = canonical_embeddings(&models.text)?;
    let levels = patches[0].sizes_px().len();
    let mut reach = vec![0usize; levels + 2];
    let mut pairs = 0usize;
    for (vi, frame) in evals.iter().enumerate() {
        for obj in &scene.objects {
            let px: Vec<usize> = (0..frame.instance.len())
                .filter(|p| frame.instance[*p] == obj.instance_id)
                .collect();
            if px.len() < 20 {
                continue;
            }
            pairs += 1;
            let q = encode_query(&models.text, &obj.type_name)?;
            let rel = |e: &[f32]| {
                let sc: Vec<f32> = canonical.iter().map(|c| cosine(e, c)).collect();
                relevance(cosine(e, &q.embedding), &sc, 10.0)
            };
            let mut best_any = 0.0f32;
            for (k, reached) in reach.iter_mut().take(levels).enumerate() {
                let mut best = 0.0f32;
                for p in px.iter().step_by(3) {
                    let (u, v) = ((p % w as usize) as u32, (p / w as usize) as u32);
                    best = best.max(rel(&patches[vi].embedding(u, v, k)?));
                }
                best_any = best_any.max(best);
                *reached += usize::from(best >= 0.85);
            }
            reach[levels] += usize::from(best_any >= 0.85);
            let fm = &outs[vi].features;
            let best_sam = px
                .iter()
                .filter(|p| fm.segmentation.mask_of_pixel[**p] != NO_MASK)
                .map(|p| rel(&fm.embeddings[fm.segmentation.mask_of_pixel[*p] as usize]))
                .fold(0.0f32, f32::max);
            reach[levels + 1] += usize::from(best_sam >= 0.85);
        }
    }
    println!(
        "{} eval views, {pairs} visible (object, view) pairs at {w} x {h}",
        evals.len()
    );
    for (k, size) in patches[0].sizes_px().iter().enumerate() {
        println!(
            "patch level {k} ({size} px): {:.1} % of pairs reach 0.85 on the object",
            100.0 * reach[k] as f64 / pairs.max(1) as f64
        );
    }
    println!(
        "any level: {:.1} %; SAM + CLIP map: {:.1} %",
        100.0 * reach[levels] as f64 / pairs.max(1) as f64,
        100.0 * reach[levels + 1] as f64 / pairs.max(1) as f64
    );
    Ok(())
}
