//! Config files merged with flags: what wins, and one `rejects_*` test per way a file is refused,
//! each checking that the error names the field (or file), what was expected and what was found.

use lavl_train_config::{
    AgentKind, Config, ConfigError, Continuity, Format, Overrides, resolve_file, resolve_text,
};

fn toml(text: &str) -> Result<Config, ConfigError> {
    resolve_text(text, Format::Toml, &Overrides::default()).map(|r| r.config)
}

fn message(text: &str, format: Format) -> String {
    resolve_text(text, format, &Overrides::default())
        .unwrap_err()
        .to_string()
}

#[test]
fn no_file_gives_the_agents_defaults() {
    let r = resolve_file(None, &Overrides::default()).unwrap();
    assert_eq!(r.config, Config::defaults(AgentKind::Lavl));
    assert_eq!((r.dataset, r.out), (None, None));
}

#[test]
fn the_file_overrides_the_preset_and_the_flags_override_the_file() {
    let text = "preset = \"pointmaze-medium-navigate\"\nagent = \"hiql\"\nlr = 0.001\nseed = 4\n\
                dataset = \"a.npz\"\nout = \"run-a\"\n";
    let r = resolve_text(text, Format::Toml, &Overrides::default()).unwrap();
    let preset = Config::preset(AgentKind::Hiql, "pointmaze-medium-navigate", false).unwrap();
    assert_eq!(r.config.agent, AgentKind::Hiql);
    assert_eq!((r.config.lr, r.config.seed), (0.001, 4));
    assert_eq!(r.config.discount, preset.discount);
    assert_eq!(r.config.env_id, "pointmaze-medium-navigate-v0");
    assert_eq!(r.dataset.as_deref(), Some(std::path::Path::new("a.npz")));
    assert_eq!(r.out.as_deref(), Some(std::path::Path::new("run-a")));

    let flags = Overrides {
        agent: Some(AgentKind::Lavl),
        preset: Some("antmaze-medium-navigate".into()),
        lr: Some(0.01),
        steps: Some(9),
        continuity: Some(Continuity::Paper),
        dataset: Some("b.npz".into()),
        ..Overrides::default()
    };
    let r = resolve_text(text, Format::Toml, &flags).unwrap();
    let preset = Config::preset(AgentKind::Lavl, "antmaze-medium-navigate", false).unwrap();
    assert_eq!(r.config.agent, AgentKind::Lavl);
    assert_eq!((r.config.lr, r.config.steps, r.config.seed), (0.01, 9, 4));
    assert_eq!(r.config.continuity, Continuity::Paper);
    assert_eq!(r.config.high_alpha, preset.high_alpha);
    assert_eq!(r.dataset.as_deref(), Some(std::path::Path::new("b.npz")));
    assert_eq!(r.out.as_deref(), Some(std::path::Path::new("run-a")));
}

#[test]
fn minimal_tuning_from_the_file_or_the_flag() {
    let file = toml("preset = \"antmaze-medium-navigate\"\nminimal_tuning = true\n").unwrap();
    let flag = resolve_text(
        "preset = \"antmaze-medium-navigate\"\n",
        Format::Toml,
        &Overrides {
            minimal_tuning: true,
            ..Overrides::default()
        },
    )
    .unwrap()
    .config;
    let expected = Config::preset(AgentKind::Lavl, "antmaze-medium-navigate", true).unwrap();
    assert_eq!(file, expected);
    assert_eq!(flag, expected);
}

#[test]
fn a_runs_config_json_reads_back_as_the_same_config() {
    let mut c = Config::preset(AgentKind::Gcivl, "pointmaze-giant-stitch", false).unwrap();
    c.grad_clip = Some(5.0);
    let json = serde_json::to_string(&c).unwrap();
    let r = resolve_text(&json, Format::Json, &Overrides::default()).unwrap();
    assert_eq!(r.config, c);
}

#[test]
fn nested_fields_merge_as_a_whole() {
    let c = toml("[value_goals]\np_cur = 0.1\np_traj = 0.4\np_rand = 0.5\ngeom = false\n").unwrap();
    assert_eq!(
        (
            c.value_goals.p_cur,
            c.value_goals.p_traj,
            c.value_goals.geom
        ),
        (0.1, 0.4, false)
    );
}

#[test]
fn rejects_an_unknown_field() {
    let msg = message("batch_sise = 4\n", Format::Toml);
    assert!(
        msg.starts_with("config field `batch_sise`: unknown (expected one of ")
            && msg.contains("batch_size"),
        "{msg}"
    );
}

#[test]
fn rejects_a_field_of_the_wrong_type() {
    let msg = message("batch_size = \"big\"\n", Format::Toml);
    assert!(
        msg.starts_with(
            "config field `batch_size`: expected a value like 1024 (the default's), found \"big\""
        ),
        "{msg}"
    );
    let msg = message("{\"lr\": [1]}", Format::Json);
    assert!(
        msg.starts_with("config field `lr`: expected a value like 0.0003"),
        "{msg}"
    );
}

#[test]
fn rejects_an_unknown_field_inside_a_nested_one() {
    let msg = message(
        "[actor_goals]\np_cur = 0.0\np_traj = 1.0\np_rand = 0.0\ngeom = false\np_other = 1\n",
        Format::Toml,
    );
    assert!(
        msg.starts_with("config field `actor_goals`: expected a value like")
            && msg.contains("p_other"),
        "{msg}"
    );
}

#[test]
fn rejects_an_unknown_agent() {
    let msg = message("agent = \"sac\"\n", Format::Toml);
    assert_eq!(
        msg,
        "config field `agent`: expected one of lavl, hiql, gcivl, gcbc, gciql, qrl, crl, lavl-hv, found \"sac\""
    );
}

#[test]
fn rejects_an_unknown_preset() {
    let msg = message("preset = \"antmaze-huge-navigate\"\n", Format::Toml);
    assert!(
        msg.starts_with("config field `preset`: expected one of pointmaze-medium-navigate")
            && msg.ends_with("found antmaze-huge-navigate"),
        "{msg}"
    );
}

#[test]
fn rejects_a_preset_dataset_or_out_that_is_not_a_string() {
    for key in ["preset", "dataset", "out"] {
        let msg = message(&format!("{key} = 3\n"), Format::Toml);
        assert_eq!(
            msg,
            format!("config field `{key}`: expected a string, found 3")
        );
    }
}

#[test]
fn rejects_a_minimal_tuning_that_is_not_a_bool() {
    let msg = message("minimal_tuning = \"yes\"\n", Format::Toml);
    assert_eq!(
        msg,
        "config field `minimal_tuning`: expected true or false, found \"yes\""
    );
}

#[test]
fn rejects_a_top_level_that_is_not_a_table() {
    let msg = message("[1, 2]", Format::Json);
    assert_eq!(
        msg,
        "config file (text): expected a table (object) at the top level, found [1,2]"
    );
}

#[test]
fn rejects_malformed_toml_and_json_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    for (name, text, syntax) in [
        ("c.toml", "lr = = 1", "TOML"),
        ("c.json", "{\"lr\": ", "JSON"),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        let msg = resolve_file(Some(&path), &Overrides::default())
            .unwrap_err()
            .to_string();
        assert!(
            msg.starts_with(&format!("config file {}: {syntax}: ", path.display())),
            "{msg}"
        );
    }
}

#[test]
fn rejects_a_file_that_cannot_be_read() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("missing.toml");
    let e = resolve_file(Some(&path), &Overrides::default()).unwrap_err();
    assert!(matches!(e, ConfigError::Io { .. }), "{e:?}");
    assert!(
        e.to_string()
            .starts_with(&format!("config file {}: ", path.display()))
    );
}

#[test]
fn long_values_are_shortened_in_errors() {
    let long = "x".repeat(500);
    let msg = message(&format!("out = [\"{long}\"]\n"), Format::Toml);
    assert!(msg.len() < 200 && msg.ends_with("..."), "{msg}");
}

#[test]
fn rejects_qrl_goals_of_part_of_the_observation() {
    // QRL's one encoder reads states and goals alike, so goals must be whole observations.
    let mut c = Config::defaults(AgentKind::Qrl);
    c.goal_dims = 2;
    let msg = c.goal_dim(29).unwrap_err().to_string();
    assert_eq!(
        msg,
        "config field `goal_dims`: expected 0 for qrl (its one encoder reads goals as whole observations), found 2"
    );
    c.goal_dims = 0;
    assert_eq!(c.goal_dim(29).unwrap(), 29);
}

#[test]
fn rejects_a_qrl_latent_of_no_whole_iqe_components_and_a_nonpositive_margin() {
    let mut c = Config::defaults(AgentKind::Qrl);
    c.latent_dim = 12;
    let msg = c.validate().unwrap_err().to_string();
    assert!(
        msg.starts_with("config field `latent_dim`: expected a positive multiple of 8")
            && msg.ends_with("found 12"),
        "{msg}"
    );
    c.latent_dim = 16;
    c.dual_margin = 0.0;
    let msg = c.validate().unwrap_err().to_string();
    assert_eq!(
        msg,
        "config field `dual_margin`: expected a positive finite margin, found 0"
    );
    c.dual_margin = 0.05;
    c.validate().unwrap();
}
