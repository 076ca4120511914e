#![allow(missing_docs)]

#[global_allocator]
static ALLOCATOR: vmsoft_alloc::HugePageAllocator = vmsoft_alloc::HugePageAllocator;
use rand::{Rng, SeedableRng};
use vmsoft::geometry::{PeriodicBox, Tessellation};
fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(10000);
    let reps: usize = std::env::args()
        .nth(2)
        .map(|s| s.parse().unwrap())
        .unwrap_or(20);
    let l = (n as f64).sqrt();
    let b = PeriodicBox::square(l).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let pts: Vec<[f64; 2]> = (0..n)
        .map(|_| [rng.random::<f64>() * l, rng.random::<f64>() * l])
        .collect();
    let t0 = std::time::Instant::now();
    for _ in 0..reps {
        std::hint::black_box(Tessellation::new(&pts, b).unwrap());
    }
    println!(
        "{:.3} us per point",
        t0.elapsed().as_secs_f64() / (reps * n) as f64 * 1e6
    );
}
