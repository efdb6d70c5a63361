"""Reading run directories and what is made of them: results, the cross-engine verdict, tables,
figures, compact export and the speed report."""
