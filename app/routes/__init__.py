"""The HTTP routes: one module per resource (see app.main.ROUTERS)."""
