// Memory-bandwidth reference for the roofline in BENCHMARKS.md (speed16 section).
// Build and run: gcc -O3 -march=native -fopenmp scripts/bench_stream_triad.c -o /tmp/triad && OMP_NUM_THREADS=2 /tmp/triad
// STREAM-style triad a[i] = b[i] + s*c[i], f64, 3 x 268 MB arrays (805 MB, beyond the 480 MB L3), best of 10.
#include <stdio.h>
#include <stdlib.h>
#include <omp.h>
#define N (1L<<25)
int main(){
  double *a=malloc(N*8),*b=malloc(N*8),*c=malloc(N*8);
  #pragma omp parallel for
  for(long i=0;i<N;i++){a[i]=0;b[i]=1;c[i]=2;}
  double best=1e30;
  for(int r=0;r<10;r++){
    double t=omp_get_wtime();
    #pragma omp parallel for
    for(long i=0;i<N;i++) a[i]=b[i]+3.0*c[i];
    t=omp_get_wtime()-t; if(t<best)best=t;
  }
  printf("threads %d triad %.2f GB/s (a[7]=%g)\n", omp_get_max_threads(), 3.0*8*N/best/1e9, a[7]);
  return 0;
}
