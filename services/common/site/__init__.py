"""The site a fleet shares: its layout (LIF), keep-outs, the trucks\x27 footprints and what they sweep."""
