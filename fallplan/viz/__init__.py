"""Drawing: matplotlib figures and (later) Meshcat scenes. The core never imports this package."""
