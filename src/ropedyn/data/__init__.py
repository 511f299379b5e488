"""ropedyn.data"""
