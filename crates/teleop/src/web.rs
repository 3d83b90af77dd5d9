//! The page `aplomb pose` serves on its port: plain HTML, CSS and JavaScript written for this
//! server (no build step, no third-party code), embedded in the binary. The 3-D view is a 2-D
//! canvas with its own perspective projection and orbit camera.

const INDEX: &str = include_str!("../web/index.html");
const SCRIPT: &str = include_str!("../web/app.js");
const STYLE: &str = include_str!("../web/style.css");

/// The content type and body of the asset at `path` (the query string ignored).
pub(crate) fn asset(path: &str) -> Option<(&'static str, &'static str)> {
    let path = path.split(['?', '#']).next().unwrap_or("");
    match path {
        "/" | "/index.html" => Some(("text/html; charset=utf-8", INDEX)),
        "/app.js" => Some(("text/javascript; charset=utf-8", SCRIPT)),
        "/style.css" => Some(("text/css; charset=utf-8", STYLE)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_page_and_its_assets_are_served_and_nothing_else() {
        assert!(asset("/").unwrap().1.contains("app.js"));
        assert!(asset("/?token=x").is_some());
        assert_eq!(asset("/app.js").unwrap().0, "text/javascript; charset=utf-8");
        assert!(asset("/style.css").is_some());
        for path in ["/../Cargo.toml", "/src/web.rs", "/favicon.ico", "", "app.js"] {
            assert!(asset(path).is_none(), "{path}");
        }
    }
}
