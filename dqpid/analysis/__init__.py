"""After-the-fact analysis: metrics of a run, reading recordings, figures and reports."""
