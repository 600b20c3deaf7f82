"""mkdocs hook: the scenario reference page is generated from the schema at build time."""

from safetrack.config.reference import scenario_reference

MARKER = "<!-- scenario-reference -->"


def on_page_markdown(markdown: str, page, config, files) -> str:
    if MARKER in markdown:
        return markdown.replace(MARKER, scenario_reference())
    return markdown
