//! A text picture of the world, for people.
//!
//! Each cell is two characters wide so that the grid looks square in a
//! terminal: `@` in the first column when the robot stands there, then the
//! cell's content in the second (`.` empty, `#` wall, or the fruit type's
//! glyph). Glyphs are the first letter of each type's name when those are
//! distinct, digits otherwise. [`Palette`] adds ANSI colours; terminal UIs
//! can instead read the cells through [`FruitWorld`]'s accessors and draw
//! with the same [`glyphs`].

use std::fmt::Write;

use crate::world::FruitWorld;

/// One glyph per fruit type: first letters if they are all distinct
/// (lower-case), else the type index as a digit or letter.
pub fn glyphs(fruit_types: &[String]) -> Vec<char> {
    let firsts: Vec<char> = fruit_types
        .iter()
        .map(|name| name.chars().next().map_or('?', |c| c.to_ascii_lowercase()))
        .collect();
    let distinct = firsts.iter().enumerate().all(|(i, c)| !firsts[..i].contains(c));
    if distinct && firsts.iter().all(|c| c.is_alphanumeric() && *c != '@') {
        firsts
    } else {
        (0..fruit_types.len())
            .map(|i| char::from_digit((i % 36) as u32, 36).unwrap_or('?'))
            .collect()
    }
}

/// ANSI colours for fruit types, by index (red, green, blue, then others).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Palette {
    /// Plain text.
    Plain,
    /// ANSI 16-colour escapes.
    Ansi,
}

/// The colour of each fruit type, by index, as ANSI colour numbers: red,
/// green, blue, yellow, magenta, cyan (then round again).
const FRUIT_COLOURS: [u8; 6] = [1, 2, 4, 3, 5, 6];

/// The ANSI colour number (0-7) of fruit type `kind`: every front end
/// paints a type the same colour.
pub fn colour_number(kind: usize) -> u8 {
    FRUIT_COLOURS[kind % FRUIT_COLOURS.len()]
}

/// The ANSI foreground code of fruit type `kind` (`"31"` for red, ...).
pub fn ansi_colour(kind: usize) -> String {
    format!("3{}", colour_number(kind))
}

/// Draws the world as text, one line per row, with a legend line at the end.
pub fn render(world: &FruitWorld, palette: Palette) -> String {
    let config = world.config();
    let glyphs = glyphs(&config.fruit_types);
    let paint = |text: String, code: &str| match palette {
        Palette::Plain => text,
        Palette::Ansi => format!("\x1b[{code}m{text}\x1b[0m"),
    };
    let mut out = String::new();
    let robot = world.agent();
    for y in 0..config.height as u32 {
        for x in 0..config.width as u32 {
            let here = robot.0 == x && robot.1 == y;
            out.push_str(&if here { paint("@".into(), "1") } else { " ".into() });
            let content = if world.is_wall(x, y) {
                paint("#".into(), "90")
            } else if let Some(kind) = world.fruit_at(x, y) {
                paint(glyphs[kind].to_string(), &ansi_colour(kind))
            } else {
                ".".into()
            };
            out.push_str(&content);
        }
        out.push('\n');
    }
    let legend: Vec<String> = config
        .fruit_types
        .iter()
        .zip(&glyphs)
        .enumerate()
        .map(|(k, (name, g))| format!("{} {name}", paint(g.to_string(), &ansi_colour(k))))
        .collect();
    let _ = write!(out, "@ robot  # wall  {}", legend.join("  "));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Cell, Layout, Task, WorldConfig};

    #[test]
    fn draws_robot_fruit_and_walls() {
        let config = WorldConfig {
            width: 3,
            height: 2,
            fruits_per_type: 1,
            walls: vec![Cell(1, 1)],
            ..WorldConfig::default()
        };
        let task = Task::new("t", vec![1.0; 3], vec![0.0; 3], 3).unwrap();
        let mut world = FruitWorld::new(&config, &task).unwrap();
        let mut obs = vec![0.0; config.observation_len()];
        let layout = Layout { agent: Cell(0, 0), fruits: vec![(Cell(2, 0), 0), (Cell(0, 1), 2)] };
        world.reset_to(&layout, &mut obs).unwrap();
        let text = render(&world, Palette::Plain);
        assert_eq!(text, "@. . s\n b # .\n@ robot  # wall  s strawberry  a apple  b blueberry");
        assert!(render(&world, Palette::Ansi).contains("\x1b[31ms\x1b[0m"));
    }

    #[test]
    fn clashing_names_get_digits() {
        let names = ["apple", "apricot"].map(String::from);
        assert_eq!(glyphs(&names), vec!['0', '1']);
    }
}
