//! Text for people: an error and its causes on one line, and any text made safe for a
//! terminal. Every message gaze prints or writes into a result file goes through here, so
//! an error's causes read the same wherever it ends up.
//!
//! Invariant of [`error_text`]: each cause appears once (errors that print their source
//! would otherwise say it twice), joined by ": " as anyhow's `{:#}` does; of [`printable`]:
//! no terminal escape sequence and no control character survives.

/// An error and its sources as one printable line (module doc).
pub fn error_text(error: &(dyn std::error::Error + 'static)) -> String {
    causes_text(std::iter::successors(Some(error), |e| e.source()))
}

/// Causes, outermost first, as one printable line (module doc): for an error chain that is
/// not a `std::error::Error` (anyhow's).
pub fn causes_text<'a>(
    causes: impl Iterator<Item = &'a (dyn std::error::Error + 'static)>,
) -> String {
    let mut message = String::new();
    for cause in causes {
        let text = cause.to_string();
        if message.contains(&text) {
            continue;
        }
        if !message.is_empty() {
            message.push_str(": ");
        }
        message.push_str(&text);
    }
    printable(&message)
}

/// `text` without terminal escape sequences (ESC [ … letter) and control characters; line
/// breaks and tabs become spaces. For messages that end up on a user's terminal.
pub fn printable(text: &str) -> String {
    let mut clean = String::with_capacity(text.len());
    let mut chars = text.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for d in chars.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else if c == '\n' || c == '\t' {
            clean.push(' ');
        } else if !c.is_control() {
            clean.push(c);
        }
    }
    clean
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("servo 3: cannot read: {source}")]
    struct Outer {
        source: std::io::Error,
    }

    #[test]
    fn each_cause_is_said_once_and_escapes_are_removed() {
        let e = Outer {
            source: std::io::Error::other("timed out"),
        };
        // The outer error prints its source: the source is not said again.
        assert_eq!(error_text(&e), "servo 3: cannot read: timed out");
        let plain = std::io::Error::other("port \u{1b}[31mred\u{1b}[0m\ngone");
        assert_eq!(error_text(&plain), "port red gone");
    }
}
