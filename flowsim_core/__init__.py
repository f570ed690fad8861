"""flowsim's simulator: Chiba, Muraoka and Nakagawa's behavioural models of water, smoke and fire.

This package never imports `app` or viser: it is the model, usable headless and from tests.
"""
