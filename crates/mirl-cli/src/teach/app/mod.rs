//! The teaching screen's logic and drawing, apart from the terminal: keys
//! and the clock come in as values, so tests script them and draw into
//! ratatui's test backend.

use mirl::session::{LiveSession, Notice, SessionError, Shown};
use mirl_env::Action;
use mirl_env::render::glyphs;
use ratatui::Frame;
use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style, Stylize};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, BorderType, Paragraph, Wrap};

/// The slowest and fastest pace a person can choose (steps per second).
pub const MIN_SPEED: f64 = 0.5;
/// See [`MIN_SPEED`].
pub const MAX_SPEED: f64 = 16.0;

/// What a key does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    Approve,
    Disapprove,
    Pause,
    Slower,
    Faster,
    Save,
    Quit,
}

impl Command {
    /// The command of a key press, if it has one.
    pub fn of(key: KeyEvent) -> Option<Self> {
        if key.modifiers.contains(KeyModifiers::CONTROL) {
            return matches!(key.code, KeyCode::Char('c') | KeyCode::Char('d'))
                .then_some(Command::Quit);
        }
        Some(match key.code {
            KeyCode::Up | KeyCode::Char('y') | KeyCode::Char('Y') => Command::Approve,
            KeyCode::Down | KeyCode::Char('n') | KeyCode::Char('N') => Command::Disapprove,
            KeyCode::Char(' ') | KeyCode::Char('p') => Command::Pause,
            KeyCode::Left | KeyCode::Char('-') => Command::Slower,
            KeyCode::Right | KeyCode::Char('+') | KeyCode::Char('=') => Command::Faster,
            KeyCode::Char('s') => Command::Save,
            KeyCode::Char('q') | KeyCode::Esc => Command::Quit,
            _ => return None,
        })
    }
}

/// A line of news in the panel, shown for a while.
struct Message {
    text: String,
    colour: Color,
    until: f64,
}

/// The teaching screen.
pub struct App {
    session: LiveSession,
    learner: &'static str,
    speed: f64,
    paused: bool,
    next_step_at: f64,
    last_shown: Option<Shown>,
    flash: Option<(f32, f64)>,
    messages: Vec<Message>,
    quit: bool,
    /// The last frame could not show the grid (terminal too small): the robot waits.
    hidden: bool,
}

/// The side panel's width, borders included.
const PANEL_WIDTH: usize = 48;

/// The last `width` characters of `text`, with `…` in front if cut.
fn tail(text: &str, width: usize) -> String {
    let chars: Vec<char> = text.chars().collect();
    if chars.len() <= width {
        return text.to_string();
    }
    let kept: String = chars[chars.len() - width.saturating_sub(1)..].iter().collect();
    format!("…{kept}")
}

/// A fruit type's colour: the world's palette (`mirl_env::render`), named.
fn fruit_colour(kind: usize) -> Color {
    match mirl_env::render::colour_number(kind) {
        1 => Color::Red,
        2 => Color::Green,
        3 => Color::Yellow,
        4 => Color::Blue,
        5 => Color::Magenta,
        6 => Color::Cyan,
        _ => Color::White,
    }
}

fn action_name(action: usize) -> &'static str {
    match Action::from_index(action) {
        Ok(Action::Up) => "moved up",
        Ok(Action::Down) => "moved down",
        Ok(Action::Left) => "moved left",
        Ok(Action::Right) => "moved right",
        Ok(Action::Pick) => "tried to pick",
        Err(_) => "?",
    }
}

impl App {
    /// A screen around `session`, stepping at `speed` steps per second.
    pub fn new(session: LiveSession, learner: &'static str, speed: f64) -> Self {
        Self {
            session,
            learner,
            speed: speed.clamp(MIN_SPEED, MAX_SPEED),
            paused: false,
            next_step_at: 0.0,
            last_shown: None,
            flash: None,
            messages: Vec::new(),
            quit: false,
            hidden: false,
        }
    }

    /// Whether the person asked to quit.
    pub fn quitting(&self) -> bool {
        self.quit
    }

    /// The pace, in steps per second.
    #[cfg(test)]
    pub fn speed(&self) -> f64 {
        self.speed
    }

    /// Whether the robot is paused.
    #[cfg(test)]
    pub fn paused(&self) -> bool {
        self.paused
    }

    /// The session.
    #[cfg(test)]
    pub fn session(&self) -> &LiveSession {
        &self.session
    }

    /// Gives the session back (to finish it).
    pub fn into_session(self) -> LiveSession {
        self.session
    }

    fn say(&mut self, text: String, colour: Color, now: f64) {
        self.messages.retain(|m| m.until > now);
        self.messages.push(Message { text, colour, until: now + 4.0 });
        if self.messages.len() > 3 {
            self.messages.remove(0);
        }
    }

    /// Handles a key pressed at `now` (seconds since the screen opened).
    pub fn key(&mut self, key: KeyEvent, now: f64) -> Result<(), SessionError> {
        let Some(command) = Command::of(key) else {
            return Ok(());
        };
        match command {
            Command::Approve | Command::Disapprove => {
                let value = if command == Command::Approve { 1.0 } else { -1.0 };
                // On disk when this returns: only then is it acknowledged.
                self.session.signal(value, now)?;
                self.flash = Some((value, now + 0.35));
            }
            Command::Pause => {
                self.paused = !self.paused;
                if !self.paused {
                    self.next_step_at = now + 1.0 / self.speed;
                }
            }
            Command::Slower | Command::Faster => {
                let factor = if command == Command::Faster { 2f64.sqrt() } else { 0.5f64.sqrt() };
                self.speed = (self.speed * factor).clamp(MIN_SPEED, MAX_SPEED);
                self.next_step_at = self.next_step_at.min(now + 1.0 / self.speed);
            }
            Command::Save => {
                self.session.save(now)?;
                self.say("saving the checkpoint...".into(), Color::Gray, now);
            }
            Command::Quit => self.quit = true,
        }
        Ok(())
    }

    /// Time until the robot's next step is due (what the event loop may wait).
    pub fn time_to_next_step(&self, now: f64) -> f64 {
        if self.paused { f64::INFINITY } else { (self.next_step_at - now).max(0.0) }
    }

    /// Takes the learner's news and steps the robot when a step is due.
    pub fn tick(&mut self, now: f64) -> Result<(), SessionError> {
        for notice in self.session.poll()? {
            let (text, colour) = match notice {
                Notice::Saved { path, sha256 } => (
                    format!(
                        "saved {} ({}…)",
                        path.file_name().map_or_else(
                            || path.display().to_string(),
                            |n| n.to_string_lossy().into_owned()
                        ),
                        mirl::session::log::short_hash(&sha256)
                    ),
                    Color::Green,
                ),
                Notice::SaveFailed(e) => (format!("could not save: {e}"), Color::Red),
                Notice::LearnerFailed(e) => {
                    (format!("learning stopped: {e} (feedback is still recorded)"), Color::Red)
                }
                Notice::Warning(w) => (w, Color::Yellow),
            };
            self.say(text, colour, now);
        }
        if self.paused || self.hidden || now < self.next_step_at {
            return Ok(());
        }
        self.last_shown = Some(self.session.advance(now)?);
        let period = 1.0 / self.speed;
        // Keep the pace; after a stall (a suspended terminal), start afresh.
        self.next_step_at = if self.next_step_at + period < now {
            now + period
        } else {
            self.next_step_at + period
        };
        Ok(())
    }

    /// Draws the screen.
    pub fn draw(&mut self, frame: &mut Frame, now: f64) {
        // The grid's box fits the grid (two columns a cell); the panel sits beside it.
        let config = self.session.world().config();
        let grid_width = (config.width * 2 + 3).max(26) as u16;
        let types = config.fruit_types.len() as u16;
        // The belief panel of an `infer` learner: a gap, a title, a legend,
        // a line a type, the told line, two of the stop estimate.
        let belief_lines = if self.session.belief().is_some() { types + 6 } else { 0 };
        let height = (config.height as u16 + 5).max(24 + types + belief_lines);
        let area = frame.area();
        let panel = PANEL_WIDTH as u16;
        if area.width < grid_width + panel || area.height < height {
            let text = format!(
                "The terminal is {}x{}; mirl teach needs {}x{}: make the window larger \
                 (the robot waits until you can see it).",
                area.width,
                area.height,
                grid_width + panel,
                height
            );
            frame.render_widget(Paragraph::new(text).wrap(Wrap { trim: true }), area);
            self.hidden = true;
            return;
        }
        self.hidden = false;
        let [row] = Layout::vertical([Constraint::Length(height)]).areas(area);
        let [grid_area, panel_area, _] = Layout::horizontal([
            Constraint::Length(grid_width),
            Constraint::Length(panel),
            Constraint::Min(0),
        ])
        .areas(row);
        self.draw_grid(frame, grid_area, now);
        self.draw_panel(frame, panel_area, now);
    }

    fn draw_grid(&self, frame: &mut Frame, area: Rect, now: f64) {
        let world = self.session.world();
        let config = world.config();
        let glyphs = glyphs(&config.fruit_types);
        let robot = world.agent();
        let mut lines = Vec::with_capacity(config.height + 2);
        for y in 0..config.height as u32 {
            let mut spans = Vec::with_capacity(config.width * 2);
            for x in 0..config.width as u32 {
                let here = robot == mirl_env::Cell(x, y);
                spans.push(if here {
                    Span::styled("@", Style::new().fg(Color::White).add_modifier(Modifier::BOLD))
                } else {
                    Span::raw(" ")
                });
                spans.push(if world.is_wall(x, y) {
                    Span::styled("#", Style::new().fg(Color::Gray))
                } else if let Some(kind) = world.fruit_at(x, y) {
                    Span::styled(
                        glyphs[kind].to_string(),
                        Style::new().fg(fruit_colour(kind)).add_modifier(Modifier::BOLD),
                    )
                } else {
                    Span::styled("·", Style::new().fg(Color::DarkGray))
                });
            }
            lines.push(Line::from(spans));
        }
        lines.push(Line::raw(""));
        lines.push(Line::from(self.last_step_text()));
        let (border, title) = match self.flash {
            Some((v, until)) if until > now && v > 0.0 => (Color::Green, " + approved "),
            Some((_, until)) if until > now => (Color::Red, " - disapproved "),
            _ if self.paused => (Color::Yellow, " paused "),
            _ => (Color::DarkGray, " the robot "),
        };
        let block = Block::bordered()
            .border_type(BorderType::Rounded)
            .border_style(Style::new().fg(border))
            .title(Span::styled(title, Style::new().fg(border).bold()));
        frame.render_widget(Paragraph::new(lines).block(block), area);
    }

    fn last_step_text(&self) -> Vec<Span<'static>> {
        let types = &self.session.world().config().fruit_types;
        match self.last_shown {
            None => vec![Span::raw("starting...")],
            Some(Shown::Episode { index }) => {
                vec![Span::raw(format!("episode {} begins", index + 1))]
            }
            Some(Shown::Step { action, picked, done, .. }) => {
                let mut spans = match picked {
                    Some(kind) => vec![
                        Span::raw("picked a "),
                        Span::styled(
                            types.get(kind).cloned().unwrap_or_default(),
                            Style::new().fg(fruit_colour(kind)).bold(),
                        ),
                    ],
                    None => vec![Span::raw(action_name(action).to_string())],
                };
                if done {
                    spans.push(Span::raw(" (episode over)"));
                }
                spans
            }
        }
    }

    /// What an `infer` robot believes the person likes: per fruit type,
    /// liked or disliked (or not sure yet), how sure, and what it is told
    /// this episode. Nothing for the other learners.
    fn belief_lines(&self) -> Vec<Line<'static>> {
        let Some(belief) = self.session.belief() else {
            return Vec::new();
        };
        let config = self.session.world().config();
        let glyphs = glyphs(&config.fruit_types);
        let mut lines = vec![
            Line::raw(""),
            Line::styled(
                format!(
                    "What it believes you like ({} signal{} used)",
                    belief.signals(),
                    if belief.signals() == 1 { "" } else { "s" }
                ),
                Style::new().bold(),
            ),
            Line::styled(
                " type        verdict  chance it is liked",
                Style::new().fg(Color::DarkGray),
            ),
        ];
        for (k, (name, liked)) in config.fruit_types.iter().zip(belief.liked()).enumerate() {
            let (verdict, colour) = if liked >= 0.8 {
                ("liked", Color::Green)
            } else if liked <= 0.2 {
                ("disliked", Color::Red)
            } else {
                ("not sure", Color::Yellow)
            };
            let filled = (liked * 12.0).round() as usize;
            lines.push(Line::from(vec![
                Span::styled(format!(" {} ", glyphs[k]), Style::new().fg(fruit_colour(k)).bold()),
                Span::raw(format!("{name:<11}")),
                Span::styled(format!("{verdict:<9}"), Style::new().fg(colour).bold()),
                Span::styled("█".repeat(filled.min(12)), Style::new().fg(colour)),
                Span::styled("░".repeat(12 - filled.min(12)), Style::new().fg(Color::DarkGray)),
                Span::raw(format!(" {:>3.0} %", liked * 100.0)),
            ]));
        }
        let told = self.session.told().map_or_else(
            || "-".to_string(),
            |w| w.iter().map(|v| format!("{v:+.2}")).collect::<Vec<_>>().join(" "),
        );
        lines.push(Line::styled(
            format!(" told this episode: {told}"),
            Style::new().fg(Color::DarkGray),
        ));
        lines.extend(self.stop_estimate_lines(belief.signals()));
        lines
    }

    /// What the robot estimates it would reach if teaching stopped now
    /// (two lines, whatever it says, so the panel does not jump).
    fn stop_estimate_lines(&self, signals: u64) -> [Line<'static>; 2] {
        match self.session.stop_estimate() {
            Some(e) => {
                let colour = if e.at_least >= 0.9 { Color::Green } else { Color::Yellow };
                [
                    Line::from(vec![
                        Span::raw(" If you stopped now: about "),
                        Span::styled(
                            format!("{:.0} %", 100.0 * e.median),
                            Style::new().fg(colour).bold(),
                        ),
                        Span::raw(" of the best"),
                    ]),
                    Line::raw(format!(
                        "  for you (at least {:.0} %, {:.0} chances in 10)",
                        100.0 * e.at_least,
                        10.0 * e.confidence
                    )),
                ]
            }
            None if signals > 0 => [
                Line::raw(" If you stopped now: it believes you like"),
                Line::raw("  nothing here, so it would pick nothing"),
            ],
            None => [
                Line::raw(" If you stopped now: not known until it has"),
                Line::raw("  learnt from a signal"),
            ],
        }
    }

    fn draw_panel(&mut self, frame: &mut Frame, area: Rect, now: f64) {
        let stats = self.session.stats().clone();
        let world = self.session.world();
        let config = world.config();
        let glyphs = glyphs(&config.fruit_types);
        let key = |k: &'static str, what: &'static str| {
            Line::from(vec![Span::styled(format!(" {k:<9}"), Style::new().bold()), Span::raw(what)])
        };
        let mut lines = vec![
            Line::from(vec![
                Span::raw("Episode "),
                Span::styled(stats.episodes.to_string(), Style::new().bold()),
                Span::raw(format!("   step {}/{}", world.episode().length, config.max_steps)),
            ]),
            Line::raw(format!(
                "Steps shown {}   pace {:.1} steps/s{}",
                stats.steps,
                self.speed,
                if self.paused { " (paused)" } else { "" }
            )),
            Line::from(vec![
                Span::raw(format!("Signals {}  ", stats.signals())),
                Span::styled(format!("+{}", stats.approvals), Style::new().fg(Color::Green)),
                Span::raw(" / "),
                Span::styled(format!("-{}", stats.disapprovals), Style::new().fg(Color::Red)),
            ]),
            Line::raw(format!(
                "Learner {}: {} updates{}",
                self.learner,
                self.session.policy_version(),
                if self.session.learner_failed().is_some() { " (stopped)" } else { "" }
            )),
            Line::raw(""),
            Line::styled("Collected so far", Style::new().bold()),
        ];
        let distribution = stats.distribution();
        for (k, name) in config.fruit_types.iter().enumerate() {
            let share = distribution.get(k).copied().unwrap_or(0.0);
            let filled = (share * 12.0).round() as usize;
            lines.push(Line::from(vec![
                Span::styled(format!(" {} ", glyphs[k]), Style::new().fg(fruit_colour(k)).bold()),
                Span::raw(format!("{name:<11}")),
                Span::styled("█".repeat(filled), Style::new().fg(fruit_colour(k))),
                Span::styled("░".repeat(12 - filled.min(12)), Style::new().fg(Color::DarkGray)),
                Span::raw(format!(
                    " {:>3.0}% ({}) now {}",
                    share * 100.0,
                    stats.picks.get(k).copied().unwrap_or(0),
                    stats.episode_picks.get(k).copied().unwrap_or(0)
                )),
            ]));
        }
        lines.extend(self.belief_lines());
        lines.push(Line::raw(""));
        lines.push(Line::styled("Keys", Style::new().bold()));
        lines.push(key("↑ or y", "approve: good robot"));
        lines.push(key("↓ or n", "disapprove: not that"));
        lines.push(key("← / →", "slower / faster"));
        lines.push(key("space", "pause / go on"));
        lines.push(key("s", "save the robot now"));
        lines.push(key("q / Esc", "quit (saves)"));
        lines.push(Line::raw(""));
        self.messages.retain(|m| m.until > now);
        for m in &self.messages {
            lines.push(Line::styled(m.text.clone(), Style::new().fg(m.colour)));
        }
        for (what, path) in
            [("log", self.session.log_path()), ("robot", self.session.checkpoint_path())]
        {
            lines.push(Line::styled(
                format!("{what:<5} {}", tail(&path.display().to_string(), PANEL_WIDTH - 8)),
                Style::new().fg(Color::DarkGray),
            ));
        }
        let block = Block::bordered()
            .border_type(BorderType::Rounded)
            .title(Span::styled(" mirl teach ", Style::new().bold()));
        frame.render_widget(Paragraph::new(lines).wrap(Wrap { trim: false }).block(block), area);
    }
}

#[cfg(test)]
mod tests;
