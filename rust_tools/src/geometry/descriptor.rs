//! Dense hand-crafted descriptor: the embedded stand-in for CleanDIFT features (DESIGN §5).
