"""Campaigns: a base scenario run over grids and Monte Carlo samples of scenario keys (docs/campaigns.md)."""
