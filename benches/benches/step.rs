//! criterion: `cargo bench -p lavl-benches`.

use criterion::{Criterion, criterion_group, criterion_main};
use lavl_benches::{Subject, inputs, step};
use lavl_runtime::Policy;
use lavl_runtime::blob::DType;

fn bench_step(c: &mut Criterion) {
    for (name, dtype) in [
        ("antmaze", DType::F32),
        ("antmaze", DType::F16),
        ("antmaze", DType::BF16),
        ("antmaze", DType::I8),
        ("humanoid", DType::F32),
    ] {
        let mut subject = Subject::random(name, dtype, None).unwrap();
        let (obs_dim, action_dim) = (subject.obs_dim, subject.action_dim);
        let model = subject.model().unwrap();
        let mut policy = Box::new(Policy::new(&model));
        let pairs = inputs(obs_dim, 64);
        let mut action = vec![0.0f32; action_dim];
        let mut i = 0;
        c.bench_function(&format!("step/{name}/{dtype}"), |b| {
            b.iter(|| {
                let (o, g) = &pairs[i % pairs.len()];
                i += 1;
                step(&mut policy, o, g, &mut action);
            })
        });
    }
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
