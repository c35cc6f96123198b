"""Text every generated numba module shares: the njit decorator (cached, numpy error model)
and the small njit helpers Pos, Step, Hill and HillDc that printed code and tapes call by name.
"""

JIT = '@njit(cache=True, error_model="numpy")'

PREAMBLE = f'''
{JIT}
def Pos(x):
    """max(x, 0)."""
    return x if x > 0.0 else 0.0


{JIT}
def Step(x):
    """1 for x > 0, else 0."""
    return 1.0 if x > 0.0 else 0.0


{JIT}
def Hill(c, n, ec50):
    """Normalized Hill activation of max(c, 0): f(0) = 0, f(EC50) = 1/2, f(1) = 1."""
    if c <= 0.0:
        return 0.0
    en = ec50 ** n
    b = (en - 1.0) / (2.0 * en - 1.0)
    cn = c ** n
    return b * cn / (b - 1.0 + cn)


{JIT}
def HillDc(c, n, ec50):
    """d Hill / dc, 0 for c <= 0 (no division by c)."""
    if c <= 0.0:
        return 0.0
    en = ec50 ** n
    b = (en - 1.0) / (2.0 * en - 1.0)
    d = b - 1.0 + c ** n
    return b * n * (b - 1.0) * c ** (n - 1.0) / (d * d)
'''
