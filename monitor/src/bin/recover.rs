//! `recover`: finishes a killed monitor's records (also `arm recover`; the code is
//! `monitor::recover`).

fn main() {
    monitor::recover::main()
}
