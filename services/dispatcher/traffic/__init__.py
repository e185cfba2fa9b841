"""Traffic control: routes on the site's layout turned into resources, granted ahead of each truck and released
behind it, no two trucks ever in conflict, no deadlock (``safety``). Pure: the dispatcher and the fast simulation
run the same code."""
