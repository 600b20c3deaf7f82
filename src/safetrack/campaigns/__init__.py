"""Campaigns at the edge: the audit of generated worlds, the filter bench and the BARN
challenge runner (each many seeded runs of :mod:`safetrack.simulator`)."""
