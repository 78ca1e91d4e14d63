using System.Reflection;
using System.Runtime.CompilerServices;

[assembly: AssemblyTitle("Cgp")]
[assembly: AssemblyDescription("libcgp for C#: apply learnt facial-animation editing styles (P/Invoke of cgp.h)")]
// The tests compare the internal struct layouts with the C compiler's (tests/csharp/abi_probe.c).
[assembly: InternalsVisibleTo("CgpTest")]
