//! A small network on libtorch whose loss must fall, so a broken libtorch link
//! (or a tch/libtorch version mismatch) fails CI here, not in a training run.

use host_trainer::adam::Adam;
use host_trainer::nets::Mlp;
use host_trainer::rng::Rng;
use tch::{Device, Kind, Tensor};

#[test]
fn small_mlp_fits_xor_and_loss_falls() {
    let mut rng = Rng::new(11);
    let net = Mlp::new(1, &[2, 16, 1], &mut rng, Device::Cpu);
    let mut params = net.params();
    let mut adam = Adam::new(&params, 0.05, (0.9, 0.999), 1e-8, 0.0);
    let x = Tensor::from_slice(&[0f32, 0., 0., 1., 1., 0., 1., 1.]).view([1, 4, 2]);
    let y = Tensor::from_slice(&[0f32, 1., 1., 0.]).view([1, 4, 1]);
    let loss_of = |net: &Mlp| (net.forward(&x) - &y).square().mean(Kind::Float);
    let first = loss_of(&net).double_value(&[]);
    for _ in 0..400 {
        let loss = loss_of(&net);
        Adam::zero_grad(&mut params);
        loss.backward();
        adam.step(&mut params).expect("finite gradients");
    }
    let last = loss_of(&net).double_value(&[]);
    assert!(first > 0.05, "initial loss suspiciously small: {first}");
    assert!(
        last < 0.01 && last < first / 10.0,
        "loss did not fall: {first} -> {last}"
    );
}
