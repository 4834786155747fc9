//! World-aligned global top-down map (paper §Global BEV map, Appendix map fusion).
