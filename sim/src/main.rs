//! `sim`: the in-process reference run of a scenario (also `arm sim`; the code is
//! `sim::cli`).

fn main() {
    sim::cli::main()
}
