//! The terminal: `arm top`'s loop (refresh, draw, keys) and how a frame is laid out.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::Line;
use ratatui::widgets::{Axis, Block, Chart, Dataset, GraphType, HighlightSpacing, Paragraph, Row, Table, TableState};
use ratatui::Frame;

use crate::app::{widths, App, Key};
use crate::table::{figure_lines, printable, reference_line, service_rows, Stack, COLUMNS, LEGEND};

/// A terminal view of every stack running on this host: found through the launchers'
/// registry, its figures read from each monitor's live status file (live.json in the
/// run's records directory). It only reads files: it never joins a domain.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Refreshes per second
    #[arg(long, default_value_t = 4.0, value_name = "HZ")]
    pub refresh_hz: f64,
    /// The registry of runs [default: $ARM_RUNS_DIR, else $XDG_RUNTIME_DIR/arm/runs,
    /// else /tmp/arm-runs-UID]
    #[arg(long, value_name = "DIR")]
    pub registry: Option<PathBuf>,
    /// How long a run that ended stays on the screen with its final figures, s
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    pub keep_ended_s: f64,
    /// Print the stack table once to stdout and exit (for scripts; like `top -b -n 1`)
    #[arg(long)]
    pub once: bool,
}

/// Runs `arm top` until `q`.
pub fn run(args: &Args) -> anyhow::Result<()> {
    if !(args.refresh_hz.is_finite() && (0.1..=50.0).contains(&args.refresh_hz)) {
        anyhow::bail!("--refresh-hz = {}: must be 0.1-50 Hz", args.refresh_hz);
    }
    if !(args.keep_ended_s.is_finite() && (0.0..=3600.0).contains(&args.keep_ended_s)) {
        anyhow::bail!("--keep-ended-s = {}: must be 0-3600 s", args.keep_ended_s);
    }
    let dir = args.registry.clone().unwrap_or_else(runtime::registry::dir);
    let mut app = App::new(dir, Duration::from_secs_f64(args.keep_ended_s));
    app.refresh(Instant::now());
    if args.once {
        print!("{}", app.text(runtime::files::unix_ms()));
        return Ok(());
    }
    let mut terminal = ratatui::try_init()?;
    let every = Duration::from_secs_f64(1.0 / args.refresh_hz);
    let result = (|| -> anyhow::Result<()> {
        let mut next = Instant::now();
        loop {
            if Instant::now() >= next {
                app.refresh(Instant::now());
                next = Instant::now() + every;
            }
            terminal.draw(|f| draw(f, &app, every))?;
            if event::poll(next.saturating_duration_since(Instant::now()))? {
                if let Event::Key(k) = event::read()? {
                    if k.kind == KeyEventKind::Press && app.on_key(key_of(k.code, k.modifiers)) {
                        return Ok(());
                    }
                }
            }
        }
    })();
    ratatui::try_restore()?;
    result
}

fn key_of(code: KeyCode, mods: KeyModifiers) -> Key {
    match code {
        KeyCode::Char('q') | KeyCode::Esc => Key::Quit,
        KeyCode::Char('c') if mods.contains(KeyModifiers::CONTROL) => Key::Quit,
        KeyCode::Up | KeyCode::Char('k') => Key::Up,
        KeyCode::Down | KeyCode::Char('j') => Key::Down,
        KeyCode::Enter | KeyCode::Char(' ') => Key::Toggle,
        _ => Key::Other,
    }
}

/// One frame: a title, the stack table, the selected stack's details, the keys.
fn draw(f: &mut Frame, app: &App, every: Duration) {
    let now = runtime::files::unix_ms();
    let mut rows: Vec<Vec<String>> = app.stacks.iter().map(|s| s.cells(now)).collect();
    rows.extend(app.bad.iter().map(crate::table::bad_entry_cells));
    // Borders, the header, a row per stack.
    let table_h = (rows.len() as u16 + 3).min(f.area().height / 2).max(4);
    let detail = app.detail && app.selected().is_some();
    let [title, table, rest, keys] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(table_h),
        Constraint::Min(if detail { 8 } else { 0 }),
        Constraint::Length(2),
    ])
    .areas(f.area());
    f.render_widget(
        Line::from(format!(
            "arm top: {} stack(s) · registry {} · every {:.2} s",
            app.stacks.len(),
            app.dir.display(),
            every.as_secs_f64()
        )),
        title,
    );
    draw_table(f, app, rows, table);
    if let (true, Some(s)) = (detail, app.selected()) {
        draw_detail(f, s, rest);
    } else if app.stacks.is_empty() {
        f.render_widget(
            Paragraph::new("no stack runs on this host: start one with ./launch.sh or arm run (each registers itself)"),
            rest,
        );
    }
    f.render_widget(
        Paragraph::new(vec![Line::from("↑/↓ or k/j select · enter details · q quit"), Line::from(LEGEND)]),
        keys,
    );
}

fn draw_table(f: &mut Frame, app: &App, rows: Vec<Vec<String>>, area: Rect) {
    let mut all = vec![COLUMNS.iter().map(|c| c.to_string()).collect::<Vec<_>>()];
    all.extend(rows.iter().cloned());
    let widths: Vec<Constraint> = widths(&all).into_iter().map(|w| Constraint::Length(w as u16)).collect();
    let table = Table::new(rows.into_iter().map(Row::new), widths)
        .header(Row::new(COLUMNS).style(Style::new().add_modifier(Modifier::BOLD)))
        .column_spacing(1)
        .highlight_symbol("> ")
        .highlight_spacing(HighlightSpacing::Always)
        .row_highlight_style(Style::new().add_modifier(Modifier::REVERSED))
        .block(Block::bordered().title(" stacks "));
    let mut state = TableState::default().with_selected(app.selected_index());
    f.render_stateful_widget(table, area, &mut state);
}

/// The selected stack: its service table and figures beside two plots.
fn draw_detail(f: &mut Frame, s: &Stack, area: Rect) {
    let [left, right] = Layout::horizontal([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(area);
    let Some(st) = &s.status else {
        f.render_widget(
            Paragraph::new(match &s.status_problem {
                Some(why) => printable(&format!("{why} in {}", s.entry.out.display())),
                None => printable(&format!("no live status yet in {}", s.entry.out.display())),
            })
            .block(Block::bordered().title(format!(" {} ", printable(&s.entry.domain)))),
            area,
        );
        return;
    };
    let services = service_rows(&st.summary);
    let [svc, figs] = Layout::vertical([Constraint::Length(services.len() as u16 + 3), Constraint::Min(1)]).areas(left);
    let header = ["SERVICE", "SENT", "RECEIVED", "LOST", "STALE", "BYTES"];
    let w = [24, 9, 9, 6, 6, 8].map(Constraint::Length);
    f.render_widget(
        Table::new(services.into_iter().map(Row::new), w)
            .header(Row::new(header).style(Style::new().add_modifier(Modifier::BOLD)))
            .block(Block::bordered().title(format!(" {} · services (monitor's reader) ", printable(&s.entry.domain)))),
        svc,
    );
    let mut lines: Vec<Line> = vec![Line::from(reference_line(st))];
    lines.extend(figure_lines(&st.summary).into_iter().map(Line::from));
    f.render_widget(Paragraph::new(lines).block(Block::bordered().title(" figures ")), figs);
    let [z1, gaps] = Layout::vertical([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(right);
    let z1_points: Vec<(f64, f64)> = st.history.z1_abs_deg.iter().map(|p| (p[0], p[1].max(1e-9).log10())).collect();
    plot(f, z1, " |z1| (log10 of degrees) over t (s) ", &z1_points, true);
    let gap_points: Vec<(f64, f64)> = st.history.inter_event_s.iter().map(|p| (p[0], p[1] * 1e3)).collect();
    plot(f, gaps, " inter-event time (ms) over t (s) ", &gap_points, false);
}

/// A small line or scatter plot, its axes fitted to the points.
fn plot(f: &mut Frame, area: Rect, title: &str, points: &[(f64, f64)], line: bool) {
    let span = |v: &mut dyn Iterator<Item = f64>| {
        v.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| (lo.min(x), hi.max(x)))
    };
    let (x0, x1) = span(&mut points.iter().map(|p| p.0));
    let (y0, y1) = span(&mut points.iter().map(|p| p.1));
    let block = Block::bordered().title(title.to_owned());
    if points.is_empty() {
        f.render_widget(Paragraph::new("nothing yet").block(block), area);
        return;
    }
    let (y0, y1) = if line { (y0.floor(), y1.ceil().max(y0.floor() + 1.0)) } else { (0.0, y1.max(1.0) * 1.1) };
    let x1 = x1.max(x0 + 1e-3);
    let label = |v: f64| if line { format!("1e{v:.0}") } else { format!("{v:.0}") };
    let data = Dataset::default()
        .marker(Marker::Braille)
        .graph_type(if line { GraphType::Line } else { GraphType::Scatter })
        .data(points);
    let chart = Chart::new(vec![data])
        .block(block)
        .x_axis(Axis::default().bounds([x0, x1]).labels([format!("{x0:.1}"), format!("{x1:.1}")]))
        .y_axis(Axis::default().bounds([y0, y1]).labels([label(y0), label(y1)]));
    f.render_widget(chart, area);
}
