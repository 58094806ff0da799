"""Reports: table3.md and the stability report from Jinja2 templates, and the figures."""
