//! Builds the maze MJCF from an OGBench agent XML (`maze.py`, `update_tree`).
//!
//! OGBench parses the agent XML with ElementTree, appends one box geom per wall cell and a
//! non-colliding `target` cylinder to `<worldbody>`, and moves/resizes the `floor` plane. We do the
//! same edits on the XML text so that every other byte of the fetched agent file is kept, and geoms
//! come in the same order (MuJoCo's contact order, and therefore the physics, depends on it).

use crate::maze::Maze;

/// Errors while editing the agent XML.
#[derive(Debug, thiserror::Error)]
pub enum MjcfError {
    /// A required element was not found.
    #[error("agent XML: {what} not found (expected an OGBench locomaze agent file)")]
    Missing {
        /// What was looked for.
        what: &'static str,
    },
}

/// Returns the agent XML with the maze's walls, the target marker and the resized floor.
pub fn build_maze_xml(agent_xml: &str, maze: &Maze) -> Result<String, MjcfError> {
    let mut xml = resize_floor(agent_xml, maze)?;
    let close = xml.rfind("</worldbody>").ok_or(MjcfError::Missing {
        what: "</worldbody>",
    })?;
    let mut extra = String::new();
    for w in maze.walls() {
        extra.push_str(&format!(
            "<geom name=\"block_{}_{}\" pos=\"{} {} {}\" size=\"{} {} {}\" type=\"box\" contype=\"1\" conaffinity=\"1\" material=\"wall\" />\n",
            w.cell.0, w.cell.1, w.pos[0], w.pos[1], w.pos[2], w.half_size[0], w.half_size[1], w.half_size[2]
        ));
    }
    // Target marker (states observations only in OGBench); it never collides, so it does not
    // change the physics, but it keeps geom ids aligned with OGBench's model.
    extra.push_str(
        "<geom name=\"target\" type=\"cylinder\" size=\".5 .05\" pos=\"0 0 .05\" material=\"target\" contype=\"0\" conaffinity=\"0\" />\n",
    );
    xml.insert_str(close, &extra);
    Ok(xml)
}

/// Sets `pos` and `size` on the `<geom name="floor" ...>` element.
fn resize_floor(xml: &str, maze: &Maze) -> Result<String, MjcfError> {
    let missing = MjcfError::Missing {
        what: "<geom name=\"floor\">",
    };
    let name_at = xml.find("name=\"floor\"").ok_or(missing)?;
    let start = xml[..name_at].rfind('<').ok_or(MjcfError::Missing {
        what: "<geom name=\"floor\">",
    })?;
    let end = start
        + xml[start..].find('>').ok_or(MjcfError::Missing {
            what: "<geom name=\"floor\">",
        })?;
    let tag = &xml[start..end];
    let (pos, size) = maze.floor();
    let tag = set_attr(tag, "pos", &format!("{} {} {}", pos[0], pos[1], pos[2]));
    let tag = set_attr(
        &tag,
        "size",
        &format!("{} {} {}", size[0], size[1], size[2]),
    );
    Ok(format!("{}{}{}", &xml[..start], tag, &xml[end..]))
}

/// Replaces attribute `name` in an opening tag (without its closing `>`), or appends it.
fn set_attr(tag: &str, name: &str, value: &str) -> String {
    let key = format!(" {name}=\"");
    if let Some(k) = tag.find(&key) {
        let vstart = k + key.len();
        if let Some(vlen) = tag[vstart..].find('"') {
            return format!("{}{}{}", &tag[..vstart], value, &tag[vstart + vlen..]);
        }
    }
    // Keep a self-closing '/' at the end of the tag.
    let (body, tail) = match tag.strip_suffix('/') {
        Some(b) => (b.trim_end(), "/"),
        None => (tag, ""),
    };
    format!("{body} {name}=\"{value}\"{tail}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maze::MazeSize;

    #[test]
    fn floor_attrs_replaced_and_added() {
        let t = set_attr(
            "<geom name=\"floor\" size=\"100 100 .2\" type=\"plane\"/",
            "pos",
            "1 2 0",
        );
        assert_eq!(
            t,
            "<geom name=\"floor\" size=\"100 100 .2\" type=\"plane\" pos=\"1 2 0\"/"
        );
        let t = set_attr(&t, "size", "16 16 0.2");
        assert!(t.contains("size=\"16 16 0.2\""), "{t}");
    }

    #[test]
    fn walls_appended() {
        let xml = "<mujoco><worldbody><geom name=\"floor\" type=\"plane\" size=\"100 100 .2\"/></worldbody></mujoco>";
        let out = build_maze_xml(xml, &Maze::new(MazeSize::Medium)).unwrap();
        assert_eq!(out.matches("name=\"block_").count(), 38);
        assert!(out.contains("pos=\"10 10 0\""), "{out}");
        assert!(build_maze_xml("<mujoco/>", &Maze::new(MazeSize::Medium)).is_err());
    }
}
