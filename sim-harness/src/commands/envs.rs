//! `sim-harness envs`: every env id the harness knows (`sim_harness::registry`).

use anyhow::Result;

use sim_harness::registry::FAMILIES;

pub(crate) fn run_envs() -> Result<()> {
    for f in &FAMILIES {
        println!("{}: {}", f.name, f.about);
        for id in (f.ids)() {
            println!("  {id}");
        }
    }
    Ok(())
}
