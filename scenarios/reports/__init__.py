"""Reports made from what runs and studies produce: figures (one engagement, Table 3, a sweep), text tables
and summaries, progress lines. Nothing below imports a report."""
