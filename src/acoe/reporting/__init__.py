"""Tables, robust statistics, plots and reports from the results database."""
