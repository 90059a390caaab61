"""``usv report LOG.mcap``: a self-contained HTML page of a recorded run, as the paper's Fig. 10
and Table IV: paths and track on the chart, constrained maps, risk timelines, CR vs true error."""
