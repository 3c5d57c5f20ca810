"""The recorder: every stream of a robot logged to Rerun (file or live viewer), with its views.
"""
