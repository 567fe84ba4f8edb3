use mirl::nn::{ActorCritic, FusedMlp, LossWeights, MlpShape, OptimizerConfig, UpdateBatch};
use std::time::Instant;
fn main() {
    let mut net = FusedMlp::new(
        MlpShape { obs_len: 259, hidden: vec![64, 64], actions: 5 },
        OptimizerConfig::default(),
        0,
    )
    .unwrap();
    let rows = 80;
    let obs: Vec<f32> = (0..rows * 259).map(|i| if i % 19 == 0 { 1.0 } else { 0.0 }).collect();
    let actions: Vec<u8> = (0..rows).map(|i| (i % 5) as u8).collect();
    let adv: Vec<f32> = (0..rows).map(|i| (i as f32 * 0.37).sin()).collect();
    let ret: Vec<f32> = (0..rows).map(|i| (i as f32 * 0.11).cos()).collect();
    let batch =
        UpdateBatch { observations: &obs, actions: &actions, advantages: &adv, returns: &ret };
    let w = LossWeights { ent_coef: 0.0, vf_coef: 0.5, max_grad_norm: 0.5 };
    let n = 3000;
    let t = Instant::now();
    for _ in 0..n {
        net.forward(&obs);
    }
    println!("forward 80: {:.1} us", t.elapsed().as_secs_f64() * 1e6 / n as f64);
    let t = Instant::now();
    for _ in 0..n {
        net.compute_gradients(&batch, &w);
    }
    println!("grads 80: {:.1} us", t.elapsed().as_secs_f64() * 1e6 / n as f64);
    let t = Instant::now();
    for _ in 0..n {
        net.update(&batch, &w, 1e-9);
    }
    println!("update 80: {:.1} us", t.elapsed().as_secs_f64() * 1e6 / n as f64);
}
