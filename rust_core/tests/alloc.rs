//! Stepping allocates nothing: a counting global allocator watches a batch and a single task
//! over many steps (episode resets, which build a new scenario, are allowed to allocate).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use carfollow_core::batch::{Batch, BatchBuffers};
use carfollow_core::leader::ScenarioName;
use carfollow_core::{Config, Task};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Whether this thread's allocations count: only the measuring thread's, which steps the
    /// batch itself (one thread), so the test harness's own threads cannot make it fail.
    static COUNTED: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTED.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn cfg() -> Config {
    let mut c = Config { scenario: ScenarioName::Random, ..Default::default() };
    c.random.duration = 600.0;
    // Noisy, sub-rate sensors exercise the full sensor path.
    c.sensors.lidar.noise_std = 0.05;
    c.sensors.lidar.rate_hz = 20.0;
    c
}

#[test]
fn stepping_allocates_nothing() {
    // Hold the leader's speed and steer nowhere: most episodes run; any that end are not
    // stepped again (no reset is requested in the measured window).
    // Two blocks of eight envs in SIMD lanes and one of five (three padding lanes).
    let n = 21;
    let seeds: Vec<u64> = (0..n as u64).collect();
    // One thread: the batch steps on this thread, so what is counted is the project's code
    // alone (a pool's scheduler may allocate now and then for its own queues under load).
    let mut batch = Batch::uniform(&cfg(), &seeds, 1).unwrap();
    let mut buf = BatchBuffers::for_batch(&batch);
    let actions = vec![0.0; 2 * n];
    let reset = vec![false; n];
    let mut task = Task::new(&cfg(), 3).unwrap();
    let mut obs = [0f32; 17];
    // Warm up (thread pool, lazy statics), then count.
    batch.step_or_reset(&actions, &reset, &seeds, buf.out()).unwrap();
    COUNTED.with(|c| c.set(true));
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for _ in 0..50 {
        if buf.terminated.iter().chain(&buf.truncated).any(|&d| d) {
            break;
        }
        batch.step_or_reset(&actions, &reset, &seeds, buf.out()).unwrap();
        if !task.done() {
            task.step([0.0, 0.0]).unwrap();
            task.observe(&mut obs);
            std::hint::black_box(task.info_values());
        }
    }
    let allocated = ALLOCATIONS.load(Ordering::Relaxed) - before;
    COUNTED.with(|c| c.set(false));
    assert_eq!(allocated, 0, "{allocated} allocations while stepping");
}
