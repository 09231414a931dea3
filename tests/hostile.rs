//! The hostile-input campaign in CI, small: 2 000 mutated and generated inputs of every format through
//! the commands' entry points, none of which may panic, abort or hang (`cargo bench --bench hostile` runs
//! 100 000 a format). The seeds must be accepted, and some mutated inputs must be refused and some
//! accepted, so the campaign cannot pass by refusing everything or by checking nothing.

#[path = "../benches/fuzz/mod.rs"]
mod fuzz;

#[test]
fn no_input_format_panics_on_mutated_and_generated_inputs() {
    let work = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let mut tallies = Vec::new();
    for format in fuzz::formats::formats(work.path(), &[]) {
        fuzz::formats::check_seeds(&format).unwrap_or_else(|e| panic!("{e}"));
        tallies.push(fuzz::campaign(&format, 2_000, 20261216, work.path()));
    }
    let table = fuzz::table(&tallies);
    eprintln!("{table}");
    for t in &tallies {
        assert!(t.panics.is_empty(), "{}: {:?}\n{table}", t.format, t.panics);
        assert!(t.refused > 0 && t.accepted > 0, "{}: every input got the same answer\n{table}", t.format);
        assert!(t.longest_message < 1_000, "{}: an error of {} characters", t.format, t.longest_message);
    }
}
