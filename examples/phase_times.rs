//! Times each phase of a filter step on a map (a development aid).
use f3loc::*;
use std::sync::Arc;
use std::time::Instant;

fn main() {
    let map = std::env::args()
        .nth(1)
        .unwrap_or("tests/maps/small.yaml".into());
    let fp = Floorplan::load(&map, None, &MemoryBudget::default()).unwrap();
    let d = Arc::new(
        Desdf::build(&fp, &DesdfParams::default(), &MemoryBudget::default(), None).unwrap(),
    );
    let mask = MassMask::free_space(&fp, &d, 0.0);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    lik_only(&d);
    let mut f = HistogramFilter::new(d.clone(), mask, FilterConfig::default()).unwrap();
    let rays = vec![2.0f32; 11];
    let m = GridMotion::new(0.3, 0.0, 0.1);
    pool.install(|| {
        for _ in 0..5 {
            f.reset_uniform();
            let t = Instant::now();
            f.update(&rays).unwrap();
            let t1 = t.elapsed();
            f.predict(&m).unwrap();
            let t2 = t.elapsed();
            let _ = f.estimate();
            let t3 = t.elapsed();
            println!(
                "update {:?} predict {:?} estimate {:?}",
                t1,
                t2 - t1,
                t3 - t2
            );
        }
    });
}

#[allow(dead_code)]
fn lik_only(d: &Desdf) {
    let rays = vec![2.0f32; 11];
    for _ in 0..3 {
        let t = Instant::now();
        let v = f3loc::filter::likelihood_volume(d, &rays, 40.0, 1).unwrap();
        println!("likelihood_volume {:?} {}", t.elapsed(), v[7]);
    }
}
